from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.clips import service as clip_service
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.errors import InvalidInput
from app.jobs.models import Job


def test_create_clip_from_upload_stores_file_row_and_render_job(session_factory, settings, rng):
    data = make_clip("walk", rng=rng).encode()
    with session_factory() as session:
        clip, created = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename="w.bvh",
            data=data,
            uploaded_by=None,
        )
        assert created and clip.rig == "bandai" and clip.n_frames > 2
        assert (settings.media_dir / clip.bvh_path).read_bytes() == data
        assert session.scalar(select(func.count()).select_from(Job)) == 1
        again, created_again = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename="x.bvh",
            data=data,
            uploaded_by=None,
        )
        assert again.id == clip.id and not created_again


def test_create_clip_rejects_bad_bvh_and_leaves_nothing(session_factory, settings):
    with session_factory() as session:
        with pytest.raises(InvalidInput, match="bad.bvh: not a valid BVH file: line"):
            clip_service.create_from_upload(
                session=session,
                media_dir=settings.media_dir,
                filename="bad.bvh",
                data=b"HIERARCHY\nROOT Hips\n{\n",
                uploaded_by=None,
            )
        assert session.scalar(select(func.count()).select_from(Clip)) == 0
        assert session.scalar(select(func.count()).select_from(Job)) == 0
    clips_dir = Path(settings.media_dir) / "clips"
    assert not clips_dir.exists() or not list(clips_dir.iterdir())
