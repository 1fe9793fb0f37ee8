"""The annotate page: the paper's crowd task (video, playback time, subject word, sentence).

The page itself is a shell; static/js/annotate.js drives it over the JSON API (tasks/next,
clips/{id}/annotations, sentences/check, progress). The server renders what is known up front
(the subject words, the length limit, the annotator's progress) so the page is complete at once.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.annotation import guidance as guidance_service
from app.annotation import progress as progress_service
from app.annotation import task_settings
from app.auth import AnnotatorPage
from app.clips import service as clip_service
from app.deps import SessionDep, SettingsDep
from app.errors import NotFound
from app.routing import GuardedRoute
from app.web.context import render

router = APIRouter(include_in_schema=False, route_class=GuardedRoute)

# How far before the task's playback time the video starts, so the motion is seen coming.
CUE_LEAD_S = 1.0
# Sentences per batch: the page counts "task 7 of 20" and says when a batch is done.
BATCH_SIZE = 20
# Subjects a sentence may start with besides the configured subject words; in free mode the
# stored subject is the one the sentence starts with.
COMMON_SUBJECTS = (
    "a person",
    "the person",
    "a man",
    "the man",
    "a woman",
    "the woman",
    "someone",
    "somebody",
    "he",
    "she",
    "they",
    "a figure",
    "the figure",
    "a dancer",
    "the dancer",
)


@router.get("/annotate")
def annotate_page(
    request: Request,
    user: AnnotatorPage,
    session: SessionDep,
    settings: SettingsDep,
    clip: int | None = None,
) -> Response:
    clip_error = None
    if clip is not None:
        try:
            clip_service.get(session=session, clip_id=clip)
        except NotFound as e:
            clip_error, clip = str(e), None
    progress = progress_service.get_progress(session=session, user=user)
    return render(
        request,
        "annotate.html",
        user,
        progress=progress,
        config={
            "user_id": user.id,
            "user_name": user.name,
            "subject_words": list(settings.subject_words),
            "max_chars": settings.sentence_max_chars,
            "cue_lead_s": CUE_LEAD_S,
            # A task restored after a reload takes the draft mode in force now.
            "draft_mode": task_settings.draft_mode(session=session, default=settings.draft_mode),
            "clip_id": clip,
            "progress": progress.model_dump(mode="json"),
            "batch_size": BATCH_SIZE,
            "subject_phrases": sorted(
                {w.strip().lower() for w in [*settings.subject_words, *COMMON_SUBJECTS]} - {""},
                key=len,
                reverse=True,
            ),
        },
        guidance=guidance_service.get_guidance(session=session),
        subject_words=settings.subject_words,
        max_chars=settings.sentence_max_chars,
        clip_error=clip_error,
    )
