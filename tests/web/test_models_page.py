"""Models page in Chromium: start a run, watch its progress, read its metrics, activate a version.

The live server has no worker, so a queued run stays queued until the test runs the train job
itself (``app.training.runs.execute_run``) in a thread, as the worker would.
"""

from __future__ import annotations

import threading

from playwright.sync_api import expect
from sqlalchemy import select

from app.training import judging
from app.training import runs as run_service
from app.training import versions as version_service
from app.training.models import TrainingRun
from tests.utils import make_user
from tests.utils.browser import shoot, sign_in
from tests.utils.training import build_training_data, train_now
from worker.jobs import run_place


def _execute_in_thread(session_factory, settings, run_id: int) -> threading.Thread:
    errors: list[BaseException] = []

    def work() -> None:
        try:
            with session_factory() as session:
                run_service.execute_run(session=session, run_id=run_id, place=run_place(settings))
        except BaseException as e:  # re-raised by the test through `errors`
            errors.append(e)

    thread = threading.Thread(target=work, daemon=True)
    thread.errors = errors  # type: ignore[attr-defined]
    thread.start()
    return thread


def test_start_run_shows_progress_then_metrics_chart(live_server, page, app, session_factory):
    user, _ = make_user(session_factory, "researcher", name="rhea")
    settings = app.state.settings
    build_training_data(session_factory, settings.media_dir, user.id)
    sign_in(page, live_server, "rhea")
    page.goto(f"{live_server}/models")
    expect(page.locator("#runs")).to_contain_text("No training runs yet")
    expect(page.locator("#models-table")).to_contain_text("No model yet")

    page.keyboard.press("t")  # the page's shortcut for "Start training"
    page.keyboard.press("t")  # ... pressed twice, and the button double-clicked: one run
    page.locator("#start-training").dblclick(force=True)
    expect(page.locator("#run-progress")).to_be_visible()
    expect(page.locator("#progress-stage")).to_have_text("queued, waiting for a worker")
    expect(page.locator("#start-training")).to_be_disabled()
    with session_factory() as session:
        run = session.scalars(select(TrainingRun)).one()
        assert (run.status, run.requested_by) == ("queued", user.id)
        # What a worker reports midway: the page must follow it while it polls.
        run.status, run.stage, run.progress = "running", "fit HMMs", 0.5
        session.commit()
        run_id = run.id
    expect(page.locator("#progress-stage")).to_have_text("fit HMMs")
    expect(page.locator("#progress-text")).to_have_text("50 %")
    assert page.locator("#run-progress-bar").get_attribute("value") == "0.5"

    worker = _execute_in_thread(session_factory, settings, run_id)
    expect(page.locator("#progress-text")).to_have_text("done", timeout=20_000)
    worker.join(timeout=30)
    assert not worker.errors, worker.errors
    card = page.locator(f"#run-{run_id}")
    expect(card).to_have_attribute("data-status", "succeeded")
    expect(card.locator(".badge")).to_have_text("succeeded")
    bars = card.locator("svg.accuracy-chart .bar rect")
    expect(bars).to_have_count(5)  # accuracy@1..5
    heights = [float(bars.nth(i).get_attribute("height")) for i in range(5)]
    assert heights == sorted(heights) and heights[-1] > 0  # accuracy@k never falls with k
    with session_factory() as session:
        metrics = session.get(TrainingRun, run_id).metrics
    expect(card.locator('[data-metric="bleu4"]')).to_have_text(f"{metrics['bleu4']:.3f}")
    expect(card.locator('[data-metric="rouge_l"]')).to_have_text(f"{metrics['rouge_l']:.3f}")
    expect(card.locator(".run-timings")).to_contain_text("fit HMMs")
    # The reliability diagram: a bar per probability bin of the shown sentences, at the share
    # of them that were right, and the calibration figures beside it.
    bins = metrics["reliability_top_k"]
    assert bins and sum(b["n"] for b in bins) <= 5 * metrics["n_test_segments"]
    rects = card.locator("svg.reliability .bar rect")
    expect(rects).to_have_count(len(bins))
    for i, b in enumerate(bins):
        expect(rects.nth(i).locator("title")).to_contain_text(f"{b['n']} sentences")
    expect(card.locator(".reliability-figure figcaption")).to_contain_text(
        "own crowd wrote that meaning"  # no labels in the service: the crowd's own sentences
    )
    expect(card.locator('[data-metric="ece_top_k"]')).to_have_text(
        f"{metrics['calibration_error_top_k']:.3f}"
    )
    expect(card.locator('[data-metric="brier"]')).to_have_text(f"{metrics['brier_top_k']:.3f}")
    expect(page.locator("#models-table tbody tr")).to_have_count(1)
    expect(page.locator("#models-table .badge.active")).to_have_text("active")
    expect(page.locator("#start-training")).to_be_enabled()
    shoot(page, "models")


def test_kept_inactive_version_says_why_and_activates_by_hand(
    live_server, page, app, session_factory
):
    user, _ = make_user(session_factory, "researcher", name="rolf")
    settings = app.state.settings
    build_training_data(session_factory, settings.media_dir, user.id, clips_per_action=1)
    first = train_now(session_factory, settings, user.id)
    second = train_now(session_factory, settings, user.id)
    with session_factory() as session:
        versions = {v.run_id: v for v in version_service.list_versions(session=session)}
        old, new = versions[first], versions[second]
        # Too few held-out segments to judge the second against the first: no silent swap.
        assert old.is_active and not new.is_active
        session.add(TrainingRun(status="failed", stage="features", error="<b>bad</b> file"))
        session.commit()
        old_id, new_id = old.id, new.id
    sign_in(page, live_server, "rolf")
    page.goto(f"{live_server}/models")
    expect(page.locator(f"#model-{old_id} .badge.active")).to_be_visible()
    run = page.locator(f"#run-{second}")
    expect(run.locator(".badge.kept-inactive")).to_be_visible()
    run.locator("summary").click()
    expect(run.locator(".run-kept")).to_contain_text("Not activated: kept inactive")
    expect(run.locator(".run-kept")).to_contain_text(f"{judging.MIN_JUDGE_SEGMENTS} are needed")
    # Too few clips to hold any out: the page says so instead of drawing an empty chart.
    expect(run.locator(".run-metrics-none")).to_contain_text("No test metrics")
    failed = page.locator("details.run[data-status=failed]")
    expect(failed).to_have_attribute("open", "")  # the newest run is open
    expect(failed.locator(".run-error")).to_have_text("Error: <b>bad</b> file")
    assert failed.locator(".run-error b").count() == 0
    shoot(page, "models-kept-inactive")

    page.locator(f"#model-{new_id} button.activate").focus()
    page.keyboard.press("Enter")
    expect(page.locator(f"#model-{new_id} .badge.active")).to_be_visible()
    expect(page.locator(f"#model-{old_id} button.activate")).to_be_visible()
    with session_factory() as session:
        assert [v.id for v in version_service.list_versions(session=session) if v.is_active] == [
            new_id
        ]
