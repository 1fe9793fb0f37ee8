"""The API answers what its OpenAPI document says: no 500s, no undocumented status, no valid
request refused (schemathesis once found 76 failures with ``--checks all``).

schemathesis runs against a live server as an admin, with every check and every phase that
generates requests (coverage, fuzzing, stateful), and must find nothing: no 5xx, no response
outside the documented statuses and schemas, no wrong ``Allow``, no schema-valid request
refused and no schema-violating one accepted (issue 17, point 14: there is no
schemathesis.toml any more). The suite's run is small (``MAX_EXAMPLES`` per operation);
docs/security.md gives the figures of larger ones and the command for them
(``MOTIONSCRIBE_FUZZ_EXAMPLES``, ``MOTIONSCRIBE_FUZZ_SEED``).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.demo.synthetic import make_clip
from tests.utils import make_user

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
# The suite's run; MOTIONSCRIBE_FUZZ_EXAMPLES=50 (say) for the larger one in docs/security.md.
MAX_EXAMPLES = {"sqlite": 4, "postgresql": 2}
OVERRIDE = os.environ.get("MOTIONSCRIBE_FUZZ_EXAMPLES")
SEED = 20261215


def seed_data(base: str, headers: dict[str, str]) -> None:
    """A clip with sentences and a segment, so the fuzzer finds real ids to work on."""
    bvh = make_clip("walk", rng=np.random.default_rng(1), duration_s=3.0).encode()
    with httpx.Client(base_url=f"{base}/api/v1", headers=headers, timeout=30) as api:
        clip = api.post("/clips", files={"file": ("walk.bvh", bvh)})
        assert clip.status_code == 201, clip.text
        clip_id = clip.json()["id"]
        ids = []
        for i, text in enumerate(["a person walks forward", "someone walks ahead slowly"]):
            created = api.post(
                f"/clips/{clip_id}/annotations",
                json={"time_s": 0.5 + i, "subject": "a person", "sentence": text},
            )
            assert created.status_code == 201, created.text
            ids.append(created.json()["id"])
        segment = api.post(
            f"/clips/{clip_id}/segments", json={"start_s": 0, "end_s": 2, "annotation_ids": ids}
        )
        assert segment.status_code == 201, segment.text


@pytest.mark.slow
def test_schemathesis_finds_nothing(live_server, app, settings, database_url, session_factory):
    """With every check as schemathesis ships it, no allowance: each rule of the API that a
    JSON schema can state is stated (issue 17, point 14); the few it cannot (a file that is
    BVH, times inside a clip, ids that exist) the hooks keep in the positive cases."""
    backend = "postgresql" if database_url.startswith("postgresql") else "sqlite"
    app.state.settings = settings.model_copy(
        update={"describe_per_minute": 100_000, "describe_concurrency": 8}
    )
    make_user(session_factory, "admin", name="root")
    _, headers = make_user(session_factory, "admin", name="seeder", password=None)
    seed_data(live_server, headers)
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "SCHEMATHESIS_HOOKS": "tests.security.schemathesis_hooks",
        "MOTIONSCRIBE_FUZZ_DATABASE_URL": database_url,
    }
    command = [
        str(Path(sys.executable).with_name("schemathesis")),
        "run",
        f"{live_server}/openapi.json",
        "--checks",
        "all",
        "--phases",
        "coverage,fuzzing,stateful",
        "--max-examples",
        OVERRIDE or str(MAX_EXAMPLES[backend]),
        "--seed",
        os.environ.get("MOTIONSCRIBE_FUZZ_SEED", str(SEED)),
        "--workers",
        "1",
        "--no-color",
        "--generation-database",
        "none",
    ]
    timeout = 600 if OVERRIDE is None else 7200
    done = subprocess.run(
        command, env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )
    report = ROOT / "test-output" / f"schemathesis-{backend}.txt"
    report.parent.mkdir(exist_ok=True)
    report.write_text(done.stdout + done.stderr)
    summary = done.stdout[-1500:]
    print(summary)
    failures = done.stdout.split("FAILURES", 1)[-1][:6000] if "FAILURES" in done.stdout else ""
    assert done.returncode == 0, f"{failures}\n{summary}\n(full output: {report})"
    generated = re.search(r"(\d+) generated, (\d+) passed", done.stdout)
    assert generated and int(generated[1]) > 500, summary
    assert "Stateful" in done.stdout and "❌" not in done.stdout
