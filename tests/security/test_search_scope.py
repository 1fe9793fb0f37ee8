"""An annotator's word search covers only their own sentences, so the answer cannot tell
whether another annotator wrote the word."""

from __future__ import annotations

from tests.utils import add_annotation, make_user
from tests.utils.clips import add_clip


def _found(client, headers, q):
    response = client.get("/api/v1/clips", params={"q": q}, headers=headers)
    assert response.status_code == 200, response.text
    return [c["id"] for c in response.json()], int(response.headers["x-total-count"])


def test_annotator_searches_only_own_sentences(client, session_factory, settings):
    walk = add_clip(session_factory, settings, "walk", seed=1)
    wave = add_clip(session_factory, settings, "wave", seed=2)
    alice, alice_h = make_user(session_factory, "annotator")
    bob, bob_h = make_user(session_factory, "annotator")
    _, researcher_h = make_user(session_factory, "researcher", password=None)
    add_annotation(session_factory, walk.id, alice.id, "a person strolls past the secret door")
    add_annotation(session_factory, wave.id, bob.id, "someone waves at the camera")

    # Alice's own word finds her clip; Bob's word tells her nothing.
    assert _found(client, alice_h, "secret") == ([walk.id], 1)
    assert _found(client, alice_h, "camera") == ([], 0)
    assert _found(client, bob_h, "secret") == ([], 0)
    assert _found(client, bob_h, "camera") == ([wave.id], 1)
    # Clip names are searchable by everyone ("wave-2.bvh").
    assert _found(client, alice_h, "wave") == ([wave.id], 1)
    # Researchers search every sentence.
    assert _found(client, researcher_h, "secret") == ([walk.id], 1)
    assert _found(client, researcher_h, "camera") == ([wave.id], 1)
