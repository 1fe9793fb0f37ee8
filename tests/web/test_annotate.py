"""The annotate page in a real Chromium: tasks by keyboard, quality messages, own sentences."""

from __future__ import annotations

from datetime import timedelta

import pytest
from playwright.sync_api import expect
from sqlalchemy import select

from app.annotation.models import Annotation
from app.clips.models import Clip
from tests.utils import add_annotation, make_user
from tests.utils.browser import shoot, shoot_sizes, sign_in, wait_for_js
from tests.utils.clips import FPS, add_clips


@pytest.fixture()
def dialogs(page):
    """Every JavaScript dialog the page opens (there must be none)."""
    opened: list[str] = []

    def on_dialog(dialog):
        opened.append(dialog.message)
        dialog.dismiss()

    page.on("dialog", on_dialog)
    yield opened
    assert opened == [], f"the page opened dialogs: {opened}"


def own_annotations(session_factory, user_id: int) -> list[Annotation]:
    with session_factory() as session:
        return list(
            session.scalars(
                select(Annotation).where(Annotation.annotator_id == user_id).order_by(Annotation.id)
            )
        )


def open_annotate(page, live_server, name: str, query: str = "") -> None:
    sign_in(page, live_server, name)
    page.goto(f"{live_server}/annotate{query}")
    expect(page.locator("#annotate")).to_have_attribute("data-busy", "false")


def video_state(page) -> dict:
    return page.evaluate(
        "() => { const v = document.getElementById('video');"
        " return {t: v.currentTime, paused: v.paused, ready: v.readyState}; }"
    )


def test_annotator_completes_three_tasks_by_keyboard(
    live_server, page, dialogs, session_factory, settings, media
):
    anna, _ = make_user(session_factory, "annotator", name="anna")
    add_clips(session_factory, settings, ["walk", "wave", "jump"], media=media)
    # Seven older sentences on a clip still waiting for its video: the third save is the 10th.
    (old_clip,) = add_clips(session_factory, settings, ["bow"])
    for i in range(7):
        add_annotation(session_factory, old_clip, anna.id, f"a person bows down number {i}")
    with session_factory() as session:
        for annotation in session.scalars(select(Annotation)):
            annotation.created_at -= timedelta(days=30)
        session.commit()
    open_annotate(page, live_server, "anna")
    root = page.locator("#annotate")

    # The video is cued a little before the task's time and plays; the subject word is shown.
    task = root.get_attribute("data-task")
    time_s = float(task.split("@")[1])
    expect(page.locator("#video")).to_be_visible()
    expect(page.locator("#render-notice")).to_be_hidden()
    wait_for_js(page, "() => !document.getElementById('video').paused")
    assert video_state(page)["t"] >= max(0.0, time_s - 1.0) - 0.05
    expect(page.locator("#subject-word")).to_be_visible()
    assert page.evaluate("document.activeElement.id") == "sentence"
    # Why this clip: the strategy's reason, one click away.
    page.locator("#task-why summary").click()
    expect(page.locator("#task-reason")).to_contain_text("time is")
    page.locator("#task-why summary").click()
    page.locator("#sentence").focus()

    # Esc leaves the box; then Space pauses, the arrows step one frame, / returns to the box.
    page.keyboard.press("Escape")
    page.keyboard.press("Space")
    wait_for_js(page, "() => document.getElementById('video').paused")
    before = video_state(page)["t"]
    page.keyboard.press("ArrowRight")
    wait_for_js(
        page,
        f"() => Math.abs(document.getElementById('video').currentTime - {before + 1 / FPS}) < 1e-3",
    )
    page.keyboard.press("Shift+ArrowLeft")
    wait_for_js(
        page,
        f"() => Math.abs(document.getElementById('video').currentTime - "
        f"{max(0.0, before + 1 / FPS - 1)}) < 1e-3",
    )
    page.keyboard.press("/")
    assert page.evaluate("document.activeElement.id") == "sentence"

    sentences = [
        "a person walks forward with long steps",
        "the person waves the right hand above the head",
        "someone jumps up and lands on both feet",
    ]
    tasks = []
    for i, sentence in enumerate(sentences):
        task = root.get_attribute("data-task")
        tasks.append(task)
        if i == 1:
            # Ctrl+Space plays and pauses while typing; Space itself types.
            page.evaluate("document.getElementById('video').pause()")
            page.keyboard.press("Control+Space")
            wait_for_js(page, "() => !document.getElementById('video').paused")
            page.keyboard.press("Control+Space")
            wait_for_js(page, "() => document.getElementById('video').paused")
        page.keyboard.type(sentence)
        expect(page.locator("#sentence")).to_have_value(sentence)
        page.keyboard.press("Enter")
        expect(page.locator("#save-status")).to_contain_text(f"Saved: “{sentence}”")
        expect(root).to_have_attribute("data-busy", "false")
        expect(page.locator("#sentence")).to_have_value("")
        assert root.get_attribute("data-task") != task
        assert page.evaluate("document.activeElement.id") == "sentence"
        if i == 0:
            shoot(page, "annotate")

    expect(page.locator("#p-today")).to_have_text("3")
    expect(page.locator("#p-total")).to_have_text("10")
    expect(page.locator("#p-level")).to_have_text("1")
    expect(page.locator("#thanks")).to_contain_text("Thank you! 10 sentences")
    expect(page.locator("#leaderboard li.you")).to_contain_text("anna")
    saved = own_annotations(session_factory, anna.id)[7:]
    assert [a.sentence for a in saved] == sentences
    assert [f"{a.clip_id}@{a.time_s:g}" for a in saved] == [
        f"{t.split('@')[0]}@{float(t.split('@')[1]):g}" for t in tasks
    ]


def test_skip_brings_another_task_and_shortcuts_never_type(
    live_server, page, dialogs, session_factory, settings, media
):
    from app.annotation.models import TaskSkip

    gus, _ = make_user(session_factory, "annotator", name="gus")
    clip_ids = add_clips(session_factory, settings, ["walk", "wave", "jump"], media=media)
    open_annotate(page, live_server, "gus")
    root = page.locator("#annotate")
    sentence = page.locator("#sentence")

    # Shortcut letters act, and are never typed into the sentence box they move focus to.
    page.keyboard.press("Escape")
    page.keyboard.press("m")
    expect(root).to_have_attribute("data-mode", "free")
    page.keyboard.press("Escape")
    page.keyboard.press("m")
    expect(root).to_have_attribute("data-mode", "task")
    page.keyboard.press("Escape")
    page.keyboard.press("r")
    expect(sentence).to_have_value("")

    # Every skip (button with a reason, or N) brings a clip not offered before.
    offered = [root.get_attribute("data-task")]
    page.locator("#skip-reason").select_option("broken_video")
    page.locator("#skip").click()
    expect(root).not_to_have_attribute("data-task", offered[-1])
    expect(root).to_have_attribute("data-busy", "false")
    offered.append(root.get_attribute("data-task"))
    expect(page.locator("#skip-reason")).to_have_value("")  # the reason was for that task only
    page.keyboard.press("Escape")
    page.keyboard.press("n")
    expect(root).not_to_have_attribute("data-task", offered[-1])
    expect(root).to_have_attribute("data-busy", "false")
    offered.append(root.get_attribute("data-task"))
    expect(sentence).to_have_value("")
    assert page.evaluate("document.activeElement.id") == "sentence"
    assert sorted(int(t.split("@")[0]) for t in offered) == sorted(clip_ids)

    with session_factory() as session:
        skips = session.scalars(select(TaskSkip).order_by(TaskSkip.id)).all()
        assert [(s.annotator_id, s.reason) for s in skips] == [
            (gus.id, "broken_video"),
            (gus.id, None),
        ]
        assert [s.clip_id for s in skips] == [int(t.split("@")[0]) for t in offered[:2]]

    # A sentence typed after the shortcuts holds exactly what was typed.
    page.keyboard.type("a person jumps up with both feet")
    page.keyboard.press("Enter")
    expect(page.locator("#save-status")).to_contain_text("Saved")
    (saved,) = own_annotations(session_factory, gus.id)
    assert saved.sentence == "a person jumps up with both feet"


def test_quality_problem_shows_before_submit_and_nothing_is_saved(
    live_server, page, dialogs, session_factory, settings
):
    bert, _ = make_user(session_factory, "annotator", name="bert")
    add_clips(session_factory, settings, ["bow"])
    open_annotate(page, live_server, "bert")
    page.keyboard.type("asdf qwer")
    problems = page.locator("#sentence-problems")
    # Before any submission: the check runs while typing and says what to fix.
    expect(problems.locator("li").first).to_be_visible()
    expect(problems).to_contain_text("write at least 3")
    expect(problems).to_contain_text("'asdf'")
    expect(problems).to_have_class("an-problems warn")
    assert own_annotations(session_factory, bert.id) == []

    page.keyboard.press("Enter")
    expect(page.locator("#save-status")).to_contain_text("Not saved")
    expect(problems).to_have_class("an-problems error")
    expect(problems).to_contain_text("write at least 3")
    expect(page.locator("#sentence")).to_have_value("asdf qwer")
    assert own_annotations(session_factory, bert.id) == []

    # Issue 19 bug 5: emptied and submitted, "Write a sentence first" stays (it vanished when
    # the check of the emptied box ran half a second later).
    page.keyboard.press("Control+a")
    page.keyboard.press("Backspace")
    page.keyboard.press("Enter")
    expect(problems).to_contain_text("Write a sentence first")
    page.wait_for_timeout(1500)  # past the check's delay (CHECK_DELAY_MS)
    expect(problems).to_contain_text("Write a sentence first")
    expect(problems).to_have_class("an-problems error")


def test_clip_without_video_shows_notice_and_annotates_by_time_in_free_mode(
    live_server, page, dialogs, session_factory, settings
):
    cleo, _ = make_user(session_factory, "annotator", name="cleo")
    (clip_id,) = add_clips(session_factory, settings, ["squat"])
    with session_factory() as session:
        assert session.get(Clip, clip_id).render_status == "pending"
    open_annotate(page, live_server, "cleo")
    expect(page.locator("#render-notice")).to_contain_text("waiting to be rendered")
    expect(page.locator("#render-notice")).to_contain_text("annotate by time")
    expect(page.locator("#video")).to_be_hidden()

    page.keyboard.press("Escape")
    page.keyboard.press("m")  # free mode: stamped with the current time
    expect(page.locator("#annotate")).to_have_attribute("data-mode", "free")
    page.keyboard.press("Home")
    expect(page.locator("#stamp")).to_have_text("0.00 s")
    page.keyboard.press("Shift+ArrowRight")
    page.keyboard.press("Shift+ArrowRight")
    page.keyboard.press("ArrowLeft")
    stamp = 2 - 1 / FPS
    expect(page.locator("#stamp")).to_have_text(f"{stamp:.2f} s")
    page.keyboard.press("/")
    page.keyboard.type("a person bends the knees and squats down")
    page.keyboard.press("Alt+ArrowRight")  # while typing: one frame forward
    expect(page.locator("#stamp")).to_have_text("2.00 s")
    page.keyboard.press("Enter")
    expect(page.locator("#save-status")).to_contain_text("Saved")
    (saved,) = own_annotations(session_factory, cleo.id)
    assert saved.clip_id == clip_id and saved.time_s == pytest.approx(2.0, abs=1e-3)
    assert saved.subject == settings.subject_words[0]
    expect(page.locator(".an-own-item")).to_have_count(1)
    shoot(page, "annotate-no-video")


def test_own_sentences_show_markup_as_text(live_server, page, dialogs, session_factory, settings):
    dora, _ = make_user(session_factory, "annotator", name="dora")
    (clip_id,) = add_clips(session_factory, settings, ["kick"])
    markup = "<script>alert(1)</script> a person walks"
    add_annotation(session_factory, clip_id, dora.id, markup)
    add_annotation(session_factory, clip_id, dora.id, '<img src=x onerror="alert(2)"> kicks', 0.5)
    open_annotate(page, live_server, "dora", f"?clip={clip_id}")
    texts = page.locator(".an-own-text")
    expect(texts).to_have_count(2)
    # Listed by time: the 0.5 s one first; the text is shown as typed, not run.
    assert texts.nth(1).text_content() == markup
    assert texts.nth(0).text_content() == '<img src=x onerror="alert(2)"> kicks'
    assert page.locator("#own-list script, #own-list img").count() == 0

    # Typed markup is shown escaped in the quality messages too.
    page.locator("#sentence").fill("")
    page.locator("#sentence").focus()
    page.keyboard.type("<b onmouseover=alert(3)>a person</b> walks forward")
    expect(page.locator("#sentence-problems")).to_contain_text("remove the markup")
    assert page.locator("#sentence-problems b").count() == 0


def test_edit_and_delete_own_sentence(live_server, page, dialogs, session_factory, settings):
    emil, _ = make_user(session_factory, "annotator", name="emil")
    (clip_id,) = add_clips(session_factory, settings, ["punch"])
    keep = add_annotation(session_factory, clip_id, emil.id, "a person punches with the fist")
    drop = add_annotation(session_factory, clip_id, emil.id, "a person stands still there", 3.0)
    open_annotate(page, live_server, "emil", f"?clip={clip_id}")
    item = page.locator(f'.an-own-item[data-id="{keep}"]')
    item.locator("button.edit").click()
    box = page.locator(f"#edit-{keep}")
    expect(box).to_be_focused()
    # A rejected edit keeps the text and says why next to the field.
    box.fill("qq zz")
    page.keyboard.press("Enter")
    expect(page.locator(f"#edit-{keep}-error")).to_contain_text("Not saved")
    expect(box).to_have_value("qq zz")
    edited = "a person punches forward with the right fist"
    box.fill(edited)
    page.keyboard.press("Enter")
    expect(item.locator(".an-item-status")).to_have_text("Saved")
    expect(item.locator(".an-own-text")).to_have_text(edited)

    other = page.locator(f'.an-own-item[data-id="{drop}"]')
    other.locator("button.delete").click()
    other.locator("button.danger").click()
    expect(other).to_have_count(0)
    rows = own_annotations(session_factory, emil.id)
    assert [(a.id, a.sentence) for a in rows] == [(keep, edited)]


def test_annotate_page_fits_a_phone(live_server, browser, session_factory, settings, media):
    make_user(session_factory, "annotator", name="fay")
    add_clips(session_factory, settings, ["turn-left"], media=media)
    context = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True)
    try:
        page = context.new_page()
        open_annotate(page, live_server, "fay")
        expect(page.locator("#video")).to_be_visible()
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= 390, f"horizontal scroll: the page is {width} px wide"
        video_box = page.locator(".an-video-box").bounding_box()
        assert video_box["width"] >= 370
        sentence = page.locator("#sentence")
        expect(sentence).to_be_visible()
        box = sentence.bounding_box()
        assert box["x"] >= 0 and box["x"] + box["width"] <= 390
        assert box["y"] + box["height"] <= 844, "the sentence box is below the first screen"
        shoot(page, "annotate-phone")
    finally:
        context.close()


def test_annotate_page_asks_to_sign_in(client):
    response = client.get("/annotate?clip=3", follow_redirects=False)
    assert response.status_code == 303
    assert response.headers["location"] == "/login?next=/annotate%3Fclip%3D3"


def test_annotator_comments_flags_undoes_and_fixes_a_rejected_sentence(
    live_server, page, dialogs, session_factory, settings, media
):
    from app.annotation.models import TaskSkip

    ivy, _ = make_user(session_factory, "annotator", name="ivy")
    reviewer, _ = make_user(session_factory, "researcher", name="rex")
    clip_ids = add_clips(session_factory, settings, ["walk", "wave", "jump", "bow"], media=media)
    rejected = add_annotation(session_factory, clip_ids[3], ivy.id, "a person sits on a chair", 1.0)
    with session_factory() as session:
        row = session.get(Annotation, rejected)
        row.status, row.review_reason, row.reviewed_by = "rejected", "the person bows", reviewer.id
        session.commit()
    open_annotate(page, live_server, "ivy")
    root = page.locator("#annotate")
    sentence = page.locator("#sentence")
    expect(page.locator("#batch")).to_have_text("Task 2 of 20 in this batch")  # 1 done today
    expect(page.locator("#guide")).to_have_attribute("open", "")

    # The rejected sentence is listed with its reason; fixing it sends it back for review.
    fix = page.locator(f'.an-fix-item[data-id="{rejected}"]')
    expect(fix).to_contain_text("rejected: the person bows")
    fix.get_by_role("button", name="Fix it").click()
    page.locator(f"#fix-{rejected}").fill("a person bows down politely")
    page.keyboard.press("Enter")
    expect(page.locator("#fix-section")).to_be_hidden()
    with session_factory() as session:
        row = session.get(Annotation, rejected)
        assert (row.sentence, row.status, row.review_reason) == (
            "a person bows down politely",
            "pending",
            None,
        )

    # Skip with a reason and a comment typed with shortcut letters: they are text there.
    first = root.get_attribute("data-task")
    page.locator("#skip-reason").select_option("unclear")
    page.locator("#skip-comment").fill("")
    page.locator("#skip-comment").focus()
    page.keyboard.type("turns and moves fast")
    expect(page.locator("#skip-comment")).to_have_value("turns and moves fast")
    expect(root).to_have_attribute("data-mode", "task")  # the "m" in the comment did not switch
    page.locator("#skip").click()
    expect(root).not_to_have_attribute("data-task", first)
    expect(page.locator("#skip-comment")).to_have_value("")
    # F flags the clip as broken and brings another task; the "f" is never typed.
    second = root.get_attribute("data-task")
    page.keyboard.press("Escape")
    page.keyboard.press("f")
    expect(root).not_to_have_attribute("data-task", second)
    expect(page.locator("#toast")).to_contain_text("reported as broken")
    expect(sentence).to_have_value("")
    with session_factory() as session:
        skips = session.scalars(select(TaskSkip).order_by(TaskSkip.id)).all()
        assert [(s.clip_id, s.reason, s.comment) for s in skips] == [
            (int(first.split("@")[0]), "unclear", "turns and moves fast"),
            (int(second.split("@")[0]), "broken_video", None),
        ]

    # Problems containing ";" show whole, one a line.
    page.keyboard.type("xqzvk")
    page.keyboard.press("Enter")
    expect(page.locator("#sentence-problems li").first).to_have_text(
        "the sentence has 1 word; write at least 3"
    )

    # Save, then undo the save: the sentence is deleted and back in the box, on its task.
    task = root.get_attribute("data-task")
    sentence.fill("a person jumps high with both feet")
    page.keyboard.press("Enter")
    expect(page.locator("#save-status")).to_contain_text("Saved")
    expect(root).not_to_have_attribute("data-task", task)
    expect(page.locator("#batch")).to_have_text("Task 3 of 20 in this batch")
    # The Undo button says which save it takes back (issue 19 bug 8).
    expect(page.locator("#undo-save")).to_have_text("Undo “a person jumps high with both feet”")
    page.keyboard.press("Control+z")  # the box is empty: Ctrl+Z takes back the save
    expect(page.locator("#save-status")).to_contain_text("Undone")
    expect(sentence).to_have_value("a person jumps high with both feet")
    expect(root).to_have_attribute("data-task", task)
    assert [a.id for a in own_annotations(session_factory, ivy.id)] == [rejected]
    expect(page.locator("#batch")).to_have_text("Task 2 of 20 in this batch")

    # Free mode: a sentence starting with another subject is stored with that subject.
    page.keyboard.press("Escape")
    page.keyboard.press("m")
    expect(page.locator("#subject")).to_have_value("a person")
    sentence.fill("she turns around on the spot")
    page.keyboard.press("Enter")
    expect(page.locator("#save-status")).to_contain_text("Saved")
    expect(page.locator("#subject")).to_have_value("she")
    saved = own_annotations(session_factory, ivy.id)[-1]
    assert (saved.sentence, saved.subject) == ("she turns around on the spot", "she")

    # ? opens the list of this page's shortcuts, Esc closes it; nothing is typed anywhere.
    page.keyboard.press("Escape")
    page.keyboard.press("?")
    overlay = page.locator("#help-overlay")
    expect(overlay).to_be_visible()
    expect(overlay).to_contain_text("flag the clip as broken")
    shoot(page, "annotate-help")
    page.keyboard.press("Escape")
    expect(overlay).to_be_hidden()
    expect(sentence).to_have_value("")
    shoot_sizes(page, "annotate-workflow")


DRAFT_PIECES = [
    {
        "start_s": 0.0,
        "end_s": 2.0,
        "sentence": "a person walks forward slowly",
        "predicate": "walks forward slowly",
        "probability": 0.71,
    },
    {
        "start_s": 2.0,
        "end_s": 4.0,
        "sentence": "a person turns around in place",
        "predicate": "turns around in place",
        "probability": 0.42,
    },
]


def set_draft_mode(session_factory, mode: str) -> None:
    from app.annotation import task_settings
    from app.annotation.models import TaskSettings

    with session_factory() as session:
        row = session.scalars(select(TaskSettings)).first()
        if row is None:
            session.add(TaskSettings(strategy="least-annotated", coverage_floor=2, draft_mode=mode))
        else:
            row.draft_mode = mode
        session.commit()
    task_settings.clear_cache()


def expected_draft(page) -> str:
    from app.annotation.drafts import draft_at

    time_s = float(page.locator("#annotate").get_attribute("data-task").split("@")[1])
    draft = draft_at(DRAFT_PIECES, time_s, page.locator("#subject-word").text_content())
    return draft.sentence


def test_model_drafts_are_accepted_edited_or_discarded_from_the_keyboard(
    live_server, page, dialogs, session_factory, settings, media
):
    from sqlalchemy import update

    dora, _ = make_user(session_factory, "annotator", name="dora")
    clip_ids = add_clips(
        session_factory, settings, ["walk", "wave", "jump", "bow", "squat", "kick"], media=media
    )
    with session_factory() as session:
        session.execute(
            update(Clip)
            .where(Clip.id.in_(clip_ids))
            .values(drafts=DRAFT_PIECES, uncertainty_model=5, uncertainty=0.3)
        )
        session.commit()
    set_draft_mode(session_factory, "always")
    open_annotate(page, live_server, "dora")
    root = page.locator("#annotate")
    draft, box = page.locator("#draft"), page.locator("#sentence")

    def saved_last(sentence: str) -> Annotation:
        expect(page.locator("#save-status")).to_contain_text(f"Saved: “{sentence}”")
        expect(root).to_have_attribute("data-busy", "false")
        return own_annotations(session_factory, dora.id)[-1]

    # always: the draft is offered before typing; Alt+A saves it as it is.
    expect(draft).to_be_visible()
    expect(root).to_have_attribute("data-draft", "offered")
    text = expected_draft(page)
    expect(page.locator("#draft-text")).to_have_text(text)
    expect(page.locator("#draft-meta")).to_contain_text("model v5")
    shoot(page, "annotate-draft")
    page.keyboard.press("Alt+a")
    accepted = saved_last(text)
    assert (accepted.sentence, accepted.provenance, accepted.draft_model) == (
        text,
        "draft-accepted",
        5,
    )

    # Alt+E puts the draft in the box to change; the next task offers its own draft.
    expect(draft).to_be_visible()
    text = expected_draft(page)
    page.keyboard.press("Alt+e")
    expect(box).to_have_value(text)
    assert page.evaluate("document.activeElement.id") == "sentence"
    page.keyboard.press("Backspace")  # the full stop
    page.keyboard.type(" and stops")
    page.keyboard.press("Enter")
    edited = saved_last(text[:-1] + " and stops")
    assert (edited.provenance, edited.draft_model) == ("draft-edited", 5)

    # Alt+D discards it: what is typed then is the annotator's own (a draft was seen).
    expect(draft).to_be_visible()
    page.keyboard.press("Alt+d")
    expect(draft).to_be_hidden()
    expect(box).to_have_value("")
    page.keyboard.type("a person stretches both arms out")
    page.keyboard.press("Enter")
    own = saved_last("a person stretches both arms out")
    assert (own.provenance, own.draft_model) == ("typed", 5)

    # after-typing: the first Enter shows the draft to compare; Enter again keeps one's own.
    set_draft_mode(session_factory, "after-typing")
    page.reload()
    expect(root).to_have_attribute("data-busy", "false")
    expect(draft).to_be_hidden()
    n_before = len(own_annotations(session_factory, dora.id))
    page.keyboard.type("someone leans forward a little")
    page.keyboard.press("Enter")
    expect(root).to_have_attribute("data-draft", "compare")
    expect(page.locator("#draft-intro")).to_contain_text("Enter keeps yours")
    expect(page.locator("#draft-discard")).to_contain_text("Keep mine")
    assert len(own_annotations(session_factory, dora.id)) == n_before  # not saved yet
    shoot(page, "annotate-draft-compare")
    page.keyboard.press("Enter")
    kept = saved_last("someone leans forward a little")
    assert (kept.provenance, kept.draft_model) == ("typed", 5)

    # ... or Alt+A takes the model's sentence instead.
    expect(draft).to_be_hidden()
    page.keyboard.type("a person is doing something")
    page.keyboard.press("Enter")
    expect(draft).to_be_visible()
    text = expected_draft(page)
    page.keyboard.press("Alt+a")
    taken = saved_last(text)
    assert (taken.provenance, taken.draft_model) == ("draft-accepted", 5)

    # off: no draft, the sentence is saved at the first Enter.
    set_draft_mode(session_factory, "off")
    page.reload()
    expect(root).to_have_attribute("data-busy", "false")
    page.keyboard.type("a person kicks with the left foot")
    page.keyboard.press("Enter")
    unaided = saved_last("a person kicks with the left foot")
    assert (unaided.provenance, unaided.draft_model) == ("typed", None)
    expect(draft).to_be_hidden()
