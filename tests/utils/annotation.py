"""Sentences posted over the API as an annotator would."""

from __future__ import annotations

SENTENCE = "A person walks forward slowly."


def post_annotation(client, headers, clip_id, *, time_s=0.5, subject="a person", sentence=SENTENCE):
    return client.post(
        f"/api/v1/clips/{clip_id}/annotations",
        json={"time_s": time_s, "subject": subject, "sentence": sentence},
        headers=headers,
    )


# A clip's drafts as the worker's uncertainty job stores them (Clip.drafts): a 3 s clip's timeline.
DRAFT_PIECES = [
    {
        "start_s": 0.0,
        "end_s": 1.5,
        "sentence": "a person walks forward",
        "predicate": "walks forward",
        "probability": 0.8,
    },
    {"start_s": 1.5, "end_s": 2.0, "sentence": None, "predicate": None, "probability": None},
    {
        "start_s": 2.0,
        "end_s": 3.0,
        "sentence": "waving with both hands",
        "predicate": None,
        "probability": 0.4,
    },
]
