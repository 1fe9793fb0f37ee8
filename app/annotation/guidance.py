"""The annotators' instructions: what to write, with good and bad examples; admins edit them.

One row holds them; before an admin saves any, the defaults below are shown. Everything is plain
text (pages put it in as text, never as HTML); blank lines separate paragraphs.
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.annotation.models import Guidance
from app.annotation.schemas import (
    GUIDANCE_MAX_EXAMPLE_CHARS,
    GUIDANCE_MAX_EXAMPLES,
    GUIDANCE_MAX_INSTRUCTIONS_CHARS,
    GuidanceExample,
    GuidancePublic,
    GuidanceUpdate,
)
from app.errors import InvalidInput
from app.users.models import User

MAX_INSTRUCTIONS_CHARS = GUIDANCE_MAX_INSTRUCTIONS_CHARS
MAX_EXAMPLES = GUIDANCE_MAX_EXAMPLES
MAX_EXAMPLE_CHARS = GUIDANCE_MAX_EXAMPLE_CHARS

DEFAULT_INSTRUCTIONS = """Watch the clip and describe, in one English sentence, what the subject \
starts doing at the marked time. Write what the body does (walks, bows, kicks with the left leg), \
not what you imagine the person thinks.

Use the subject word you are given (or, in free mode, any subject such as "a person" or "she"). \
Mention the direction, the speed or the body part when they matter. One motion per sentence: \
if the person does two things one after the other, describe the one at the marked time.

Cannot tell what happens, or the video is broken? Skip the task (N) and say why: that helps as \
much as a sentence."""

DEFAULT_GOOD = [
    GuidanceExample(
        sentence="a person walks forward and waves with the right hand",
        why="says what the body does, which hand, and which way",
    ),
    GuidanceExample(sentence="he bows deeply and slowly", why="one motion, with how it is done"),
    GuidanceExample(
        sentence="someone kicks high with the left leg", why="names the limb and the motion"
    ),
]
DEFAULT_BAD = [
    GuidanceExample(sentence="nice moves", why="says nothing about the motion"),
    GuidanceExample(sentence="he is doing something with his body", why="too vague to learn from"),
    GuidanceExample(
        sentence="a person is sad because he lost his job",
        why="a story, not what the body does",
    ),
]


def _row(session: Session) -> Guidance | None:
    return session.scalar(select(Guidance).order_by(Guidance.id).limit(1))


def get_guidance(*, session: Session) -> GuidancePublic:
    """The instructions and examples annotators see (the defaults until an admin edits them)."""
    row = _row(session)
    if row is None:
        return GuidancePublic(
            instructions=DEFAULT_INSTRUCTIONS,
            good_examples=DEFAULT_GOOD,
            bad_examples=DEFAULT_BAD,
            updated_at=None,
            updated_by=None,
            is_default=True,
        )
    editor = session.get(User, row.updated_by) if row.updated_by is not None else None
    return GuidancePublic(
        instructions=row.instructions,
        good_examples=[GuidanceExample(**e) for e in row.good_examples],
        bad_examples=[GuidanceExample(**e) for e in row.bad_examples],
        updated_at=row.updated_at,
        updated_by=editor.name if editor else None,
        is_default=False,
    )


def _clean_examples(examples: list[GuidanceExample], kind: str) -> list[dict[str, str]]:
    if len(examples) > MAX_EXAMPLES:
        raise InvalidInput(f"give at most {MAX_EXAMPLES} {kind} examples (got {len(examples)})")
    out = []
    for i, example in enumerate(examples, start=1):
        sentence = " ".join(example.sentence.split())
        why = " ".join(example.why.split())
        if not sentence:
            raise InvalidInput(f"{kind} example {i} has no sentence")
        # As sent, as the schema states it (tidying the spaces first could let a longer pass).
        if len(example.sentence) > MAX_EXAMPLE_CHARS or len(example.why) > MAX_EXAMPLE_CHARS:
            raise InvalidInput(
                f"{kind} example {i} is too long: at most {MAX_EXAMPLE_CHARS} characters for "
                "the sentence and for the why"
            )
        out.append({"sentence": sentence, "why": why})
    return out


def update_guidance(
    *, session: Session, editor: User, guidance_in: GuidanceUpdate
) -> GuidancePublic:
    """Replace the instructions and both example lists (all checked before anything is saved)."""
    instructions = "\n\n".join(
        " ".join(p.split()) for p in guidance_in.instructions.replace("\r\n", "\n").split("\n\n")
    ).strip()
    problems = []
    if not instructions:
        problems.append("the instructions are empty: say what annotators should write")
    if len(guidance_in.instructions) > MAX_INSTRUCTIONS_CHARS:
        problems.append(
            f"the instructions have {len(guidance_in.instructions)} characters; at most "
            f"{MAX_INSTRUCTIONS_CHARS}"
        )
    good = bad = []
    try:
        good = _clean_examples(guidance_in.good_examples, "good")
    except InvalidInput as e:
        problems.append(str(e))
    try:
        bad = _clean_examples(guidance_in.bad_examples, "bad")
    except InvalidInput as e:
        problems.append(str(e))
    if problems:
        raise InvalidInput("; ".join(problems), problems=problems)
    row = _row(session)
    if row is None:
        row = Guidance(instructions=instructions)
        session.add(row)
    row.instructions = instructions
    row.good_examples = good
    row.bad_examples = bad
    row.updated_by = editor.id
    session.commit()
    return get_guidance(session=session)
