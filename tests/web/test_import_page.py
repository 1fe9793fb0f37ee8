"""Importing annotations on the Clips page in Chromium: choose a KIT zip, check it
(a dry run that writes nothing), import it, and see the sentences on the clip's segment page."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
from playwright.sync_api import expect
from sqlalchemy import func, select

from app.annotation.models import Annotation
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from tests.utils import make_user
from tests.utils.browser import shoot, sign_in


def kit_zip():
    """Two KIT motions with their BVHs, one sentence of which the quality checks refuse."""
    rng = np.random.default_rng(9)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for motion_id, action, sentences in (
            ("00007", "walk", ["A person walks forward.", "Someone walks ahead slowly."]),
            ("00008", "wave", ["A person waves a hand.", "qqq zzzx vvvw"]),
        ):
            archive.writestr(f"{motion_id}_annotations.json", json.dumps(sentences))
            archive.writestr(f"{motion_id}_meta.json", json.dumps({"nb_annotations": 2}))
            archive.writestr(f"{motion_id}.bvh", make_clip(action, rng=rng))
    return buffer.getvalue()


def test_import_a_kit_zip_check_first_then_import(live_server, page, session_factory):
    make_user(session_factory, "researcher", name="remy")
    sign_in(page, live_server, "remy")
    page.goto(f"{live_server}/clips")
    expect(page.locator("#import-commit")).to_be_disabled()
    page.click("#import-check")
    expect(page.locator("#import-error")).to_contain_text("Choose a file")
    page.set_input_files(
        "#import-file",
        files=[{"name": "kit.zip", "mimeType": "application/zip", "buffer": kit_zip()}],
    )
    page.select_option("#import-format", "kit")
    page.click("#import-check")
    expect(page.locator("#import-verdict")).to_contain_text("Dry run of kit.zip")
    counts = page.locator("#import-counts")
    expect(counts.locator("[data-count='Sentences new']")).to_have_text("3")
    expect(
        counts.locator('[data-count="Clips made from the archive\'s BVH files"]')
    ).to_contain_text("2 · 00007.bvh, 00008.bvh")
    expect(counts.locator("[data-count='Rows refused']")).to_have_text("1")
    page.locator("#import-refused-summary").click()
    expect(page.locator("#import-refused")).to_contain_text("00008_annotations.json sentence 2")
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Clip)) == 0
    # A changed choice needs its own check before it can be imported.
    expect(page.locator("#import-commit")).to_be_enabled()
    page.fill("#import-namespace", "kitml")
    expect(page.locator("#import-commit")).to_be_disabled()
    page.click("#import-check")
    expect(page.locator("#import-commit")).to_be_enabled()
    shoot(page, "clips-import-dry-run")
    page.click("#import-commit")
    expect(page.locator("#import-verdict")).to_contain_text("Imported kit.zip")
    expect(page.locator("#import-commit")).to_be_disabled()
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Annotation)) == 3
        clip_id = session.scalar(select(Clip.id).where(Clip.name == "00007.bvh"))
    shoot(page, "clips-import-done")
    page.goto(f"{live_server}/clips/{clip_id}/segment")
    expect(page.locator("body")).to_contain_text("Someone walks ahead slowly.")
