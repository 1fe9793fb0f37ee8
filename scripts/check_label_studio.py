"""Round trip through a real, running Label Studio: our export in, its export back, ours again.

    label-studio start --port 8089 --username you@example.com --password ... --user-token TOKEN
    .venv/bin/python scripts/check_label_studio.py --url http://127.0.0.1:8089 --token TOKEN

(Label Studio 1.20+ turns legacy tokens off per organisation; turn them on in its Organization
settings, "Access Token Settings", or pass a personal access token as ``--token``.)

Builds a small MotionScribe instance in a temporary folder (three clips at 30 and 60 fps, two
annotators, segments with sentences, a model timeline as predictions), exports it with
``GET /api/v1/export/label-studio.zip``, creates a Label Studio project from the export's
``label_config.xml``, imports ``tasks.json`` into it, exports the project as Label Studio's JSON,
imports that into an emptied MotionScribe instance (``format=label-studio``) and compares each
annotator's regions and sentences. Prints what each step did; exit status 1 when anything
differs or Label Studio refuses the tasks.
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
import sys
import tempfile
import urllib.error
import urllib.request
import zipfile
from pathlib import Path
from typing import Any

import numpy as np


def call(url: str, token: str, method: str, path: str, body: Any = None) -> tuple[int, bytes]:
    data = None if body is None else body if isinstance(body, bytes) else json.dumps(body).encode()
    kind = "Bearer" if token.count(".") == 2 else "Token"  # a personal access token is a JWT
    request = urllib.request.Request(
        url.rstrip("/") + path,
        data=data,
        method=method,
        headers={"Authorization": f"{kind} {token}", "Content-Type": "application/json"},
    )
    try:
        with urllib.request.urlopen(request, timeout=60) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def regions(tasks: list[dict[str, Any]]) -> list[tuple[Any, ...]]:
    """(clip, annotator, frames, sentences) of every annotation region, sorted."""
    out = []
    for task in tasks:
        for annotation in task.get("annotations") or []:
            found: dict[str, dict[str, Any]] = {}
            annotator = None
            for result in annotation["result"]:
                found.setdefault(result["id"], {})[result["type"]] = result["value"]
                annotator = (result.get("meta") or {}).get("annotator", annotator)
            for value in found.values():
                (span,) = value["timelinelabels"]["ranges"]
                text = tuple(value.get("textarea", {}).get("text", []))
                out.append((task["data"]["clip"], annotator, span["start"], span["end"], text))
    return sorted(out)


def build_instance(data_dir: Path, *, populate: bool = True):  # type: ignore[no-untyped-def]
    from sqlalchemy import update

    from app.annotation.models import Annotation, Segment
    from app.clips import service as clip_service
    from app.clips.models import Clip
    from app.config import Settings
    from app.demo.synthetic import make_clip
    from app.main import create_app
    from app.users import service as user_service

    app = create_app(Settings(data_dir=data_dir, allowed_hosts=["testserver"]))
    with app.state.session_factory() as session:
        admin = user_service.create(session=session, name="root", role="admin", password=None)
        token = user_service.issue_token(session=session, user=admin)
        if not populate:
            return app, token
        ann = user_service.create(session=session, name="ann", role="annotator", password=None)
        bob = user_service.create(session=session, name="bob", role="annotator", password=None)
        for i, (action, fps) in enumerate((("walk", 30.0), ("wave", 60.0), ("squat", 30.0))):
            clip, _ = clip_service.create_from_upload(
                session=session,
                media_dir=app.state.settings.media_dir,
                filename=f"{action}_{i:02d}.bvh",
                data=make_clip(action, rng=np.random.default_rng(i), fps=fps).encode(),
                uploaded_by=None,
            )
            half = clip.n_frames // 2
            spans = ((0, half, (ann, bob)), (half, clip.n_frames, (ann,)))
            for part, (start, end, writers) in enumerate(spans, start=1):
                session.add(
                    Segment(
                        clip_id=clip.id,
                        start_frame=start,
                        end_frame=end,
                        annotations=[
                            Annotation(
                                clip_id=clip.id,
                                annotator_id=w.id,
                                time_s=start / fps,
                                subject="a person",
                                sentence=f"a person does part {part} of the {action}"
                                + ("" if n == 0 else " slowly"),
                            )
                            for n, w in enumerate(writers)
                        ],
                    )
                )
            session.execute(
                update(Clip)
                .where(Clip.id == clip.id)
                .values(
                    uncertainty_model=1,
                    drafts=[
                        {
                            "start_s": 0.0,
                            "end_s": clip.duration_s,
                            "sentence": f"a {action}",
                            "predicate": action,
                            "probability": 0.7,
                        }
                    ],
                )
            )
        session.commit()
    return app, token


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", required=True, help="the running Label Studio")
    parser.add_argument("--token", required=True, help="its API token")
    args = parser.parse_args()

    from fastapi.testclient import TestClient

    from app.main import close_app

    folder = Path(tempfile.mkdtemp(prefix="motionscribe-ls-"))
    try:
        app, token = build_instance(folder / "data")
        headers = {"Authorization": f"Bearer {token}"}
        with TestClient(app) as client:
            exported = client.get("/api/v1/export/label-studio.zip", headers=headers)
            exported.raise_for_status()
            archive = zipfile.ZipFile(io.BytesIO(exported.content))
            ours = json.loads(archive.read("tasks.json"))
            config = archive.read("label_config.xml").decode()
            print(f"MotionScribe export: {len(ours)} tasks, {len(regions(ours))} regions")

            status, body = call(
                args.url,
                args.token,
                "POST",
                "/api/projects",
                {"title": "MotionScribe round trip", "label_config": config},
            )
            if status != 201:
                print(f"Label Studio refused the labeling config ({status}): {body[:300]!r}")
                return 1
            project = json.loads(body)["id"]
            status, body = call(
                args.url,
                args.token,
                "POST",
                f"/api/projects/{project}/import?commit_to_project=true",
                archive.read("tasks.json"),
            )
            print(f"Label Studio import ({status}): {body[:300].decode(errors='replace')}")
            if status != 201:
                return 1
            status, body = call(
                args.url, args.token, "GET", f"/api/projects/{project}/export?exportType=JSON"
            )
            theirs = json.loads(body)
            print(
                f"Label Studio export ({status}): {len(theirs)} tasks, "
                f"{len(regions(theirs))} regions"
            )

            # The clips come back from the export's BVHs, beside Label Studio's JSON.
            bundle = io.BytesIO()
            with zipfile.ZipFile(bundle, "w") as out:
                out.writestr("label-studio.json", body)
                for name in archive.namelist():
                    if name.startswith("clips/"):
                        out.writestr(name, archive.read(name))
        close_app(app)
        # A second, empty instance: the clips come back from the export's BVHs.
        fresh, token = build_instance(folder / "empty", populate=False)
        headers = {"Authorization": f"Bearer {token}"}
        with TestClient(fresh) as client:
            done = client.post(
                "/api/v1/import",
                headers=headers,
                files={"file": ("label-studio.zip", bundle.getvalue(), "application/zip")},
                data={"format": "label-studio", "namespace": "ls", "commit": "true"},
            )
            summary = done.json()
            print(
                f"MotionScribe import ({done.status_code}): {summary.get('n_sentences')} "
                f"sentences, {summary.get('n_segments')} segments, "
                f"{summary.get('n_refused')} refused"
            )
            again = client.get("/api/v1/export/label-studio.zip", headers=headers)
            back = json.loads(zipfile.ZipFile(io.BytesIO(again.content)).read("tasks.json"))
        close_app(fresh)
        expected = [(c, f"ls:{a}", s, e, t) for c, a, s, e, t in regions(ours)]
        same = regions(back) == expected
        print("round trip:", "equal (annotators in the ls namespace)" if same else "DIFFERS")
        if not same:
            print("  ours:", expected)
            print("  back:", regions(back))
        return 0 if same else 1
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    raise SystemExit(main())
