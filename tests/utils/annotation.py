"""Sentences posted over the API as an annotator would."""

from __future__ import annotations

SENTENCE = "A person walks forward slowly."


def post_annotation(client, headers, clip_id, *, time_s=0.5, subject="a person", sentence=SENTENCE):
    return client.post(
        f"/api/v1/clips/{clip_id}/annotations",
        json={"time_s": time_s, "subject": subject, "sentence": sentence},
        headers=headers,
    )
