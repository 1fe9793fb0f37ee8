"""Label Studio JSON: clips as video tasks with timeline regions and a sentence per region.

Label Studio (HumanSignal's labelling tool) describes a project by a labeling config and its
tasks as JSON. MotionScribe's export (``LABEL_CONFIG``) is a video with the ``TimelineLabels``
control ``motion`` (one label, ``motion``) and a per-region ``TextArea`` ``sentence``:

- a region is ``{"id", "type": "timelinelabels", "from_name": "motion", "to_name": "video",
  "value": {"ranges": [{"start": s, "end": e}], "timelinelabels": ["motion"]}}``, with Label
  Studio's frame numbers: the first frame is 1 and ``end`` is the region's last frame, so our
  frames ``[start, end)`` are ``start + 1 .. end``;
- its sentences are a ``textarea`` result with the same ``id``
  (``"value": {"text": [...]}``).

Each task holds one annotation per annotator (their regions and sentences; the annotator's name
in each result's ``meta``, which Label Studio keeps: an annotation's ``completed_by`` must be one
of Label Studio's own users, so it is left for Label Studio to set) and, from the active model,
a prediction (its timeline of the clip, each piece's top sentence, ``score`` the
mean probability), so a team can review the model's proposals in Label Studio.

Reading a Label Studio export (the JSON list of tasks), every annotation's timeline regions
become segments and their text results the sentences; region frames are the video's at the
task's ``fps`` (Label Studio's default 24 when it has none), turned into the clip's frames
through their times. Predictions are not read (they are a model's, not a person's).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Any

from app.interchange.formats import (
    FormatError,
    ImportedSentence,
    ParsedImport,
    Refusal,
    export_clip_name,
    motion_files,
    read_members,
)

CONTROL = "motion"
TEXT = "sentence"
VIDEO = "video"
LABEL = "motion"
LABEL_STUDIO_DEFAULT_FPS = 24.0
_UPLOAD_PREFIX = re.compile(r"^[0-9a-f]{8}-")  # the Video tag's frameRate when a project sets none
LABEL_CONFIG = f"""<View>
  <Header value="$clip"/>
  <Video name="{VIDEO}" value="$video" frameRate="$fps" timelineHeight="120"/>
  <TimelineLabels name="{CONTROL}" toName="{VIDEO}">
    <Label value="{LABEL}"/>
  </TimelineLabels>
  <TextArea name="{TEXT}" toName="{VIDEO}" perRegion="true" editable="true" rows="2"
            placeholder="What does the person do in this region?"/>
</View>
"""


@dataclass(frozen=True)
class Region:
    region_id: str
    start_frame: int
    end_frame: int  # exclusive
    sentences: tuple[str, ...]


def _results(regions: Sequence[Region], annotator: str | None = None) -> list[dict[str, Any]]:
    # The annotator rides in each result's ``meta``, which Label Studio keeps through its import
    # and export (an annotation's completed_by must name one of its own users).
    meta = {} if annotator is None else {"meta": {"annotator": annotator}}
    out: list[dict[str, Any]] = []
    for region in regions:
        out.append(
            {
                "id": region.region_id,
                "type": "timelinelabels",
                "from_name": CONTROL,
                "to_name": VIDEO,
                "value": {
                    "ranges": [{"start": region.start_frame + 1, "end": region.end_frame}],
                    "timelinelabels": [LABEL],
                },
                **meta,
            }
        )
        if region.sentences:
            out.append(
                {
                    "id": region.region_id,
                    "type": "textarea",
                    "from_name": TEXT,
                    "to_name": VIDEO,
                    "value": {"text": list(region.sentences)},
                    **meta,
                }
            )
    return out


def task(
    *,
    clip_id: int,
    clip_name: str,
    fps: float,
    n_frames: int,
    video: str | None,
    by_annotator: Mapping[str, Sequence[Region]],
    prediction: Sequence[Mapping[str, Any]] | None,
    model_version: int | None,
) -> dict[str, Any]:
    """One Label Studio task for a clip (see the module's docstring)."""
    annotations = [
        {"result": _results(regions, annotator)}
        for annotator, regions in sorted(by_annotator.items())
    ]
    predictions = []
    if prediction:
        pieces = [
            Region(
                region_id=f"model-{model_version}-{i}",
                start_frame=max(0, int(math.floor(float(p["start_s"]) * fps + 0.5))),
                end_frame=min(n_frames, int(math.floor(float(p["end_s"]) * fps + 0.5))),
                sentences=(str(p["sentence"]),) if p.get("sentence") else (),
            )
            for i, p in enumerate(prediction)
        ]
        pieces = [p for p in pieces if p.end_frame > p.start_frame]
        scores = [float(p.get("probability", 0.0)) for p in prediction]
        predictions.append(
            {
                "model_version": f"motionscribe-{model_version}",
                "score": round(sum(scores) / len(scores), 4) if scores else 0.0,
                "result": _results(pieces),
            }
        )
    return {
        "id": clip_id,
        "data": {
            "video": video or "",
            "clip": clip_name,
            "clip_id": clip_id,
            "fps": fps,
            "n_frames": n_frames,
        },
        "annotations": annotations,
        "predictions": predictions,
    }


def dumps(tasks: Sequence[Mapping[str, Any]]) -> str:
    return json.dumps(list(tasks), ensure_ascii=False, indent=1)


# --- reading --------------------------------------------------------------------------------


def _annotator(completed_by: Any) -> str:
    if isinstance(completed_by, Mapping):
        for key in ("email", "username", "id"):
            if completed_by.get(key) not in (None, ""):
                return str(completed_by[key])
    if completed_by not in (None, ""):
        return str(completed_by)
    return "unknown"


def _clip(data: Mapping[str, Any]) -> str | None:
    clip = data.get("clip")
    if isinstance(clip, str) and clip.strip():
        return clip.strip()
    video = data.get("video")
    if isinstance(video, str) and video.strip():
        name = PurePosixPath(video.split("?")[0].replace("\\", "/")).name
        name = _UPLOAD_PREFIX.sub("", name)  # Label Studio's uploads are "<8 hex>-<name>"
        return export_clip_name(name).rsplit(".", 1)[0] or None
    return None


def read_label_studio(data: bytes, filename: str) -> ParsedImport:
    """A Label Studio JSON export (the list of tasks), or a zip holding one and the BVHs."""
    members = read_members(data, filename)
    documents = sorted(p for p in members if p.lower().endswith(".json"))
    if not documents and len(members) == 1:
        documents = list(members)
    if not documents:
        raise FormatError(f"{filename} holds no Label Studio JSON export")
    parsed = ParsedImport("label-studio", filename, motions=motion_files(members))
    found = False
    for path in documents:
        try:
            tasks = json.loads(members[path].decode("utf-8-sig"))
        except (UnicodeDecodeError, ValueError) as e:
            raise FormatError(f"{path} is not a Label Studio JSON export: {e}") from None
        if isinstance(tasks, Mapping):
            tasks = [tasks]
        if not isinstance(tasks, list) or not all(isinstance(t, Mapping) for t in tasks):
            raise FormatError(f"{path} is not a Label Studio JSON export (a list of tasks)")
        for number, item in enumerate(tasks, start=1):
            if "data" not in item:
                continue
            found = True
            _read_task(item, f"{path} task {item.get('id', number)}", parsed)
    if not found:
        raise FormatError(f"{filename} holds no Label Studio task (objects with 'data')")
    return parsed


def _read_task(item: Mapping[str, Any], where: str, parsed: ParsedImport) -> None:
    data = item.get("data")
    clip = _clip(data) if isinstance(data, Mapping) else None
    if clip is None or not isinstance(data, Mapping):
        parsed.refused.append(Refusal(where, "the task names no clip (data.clip or data.video)"))
        return
    # Region frames count the video's frames at the Video tag's frameRate: the task's "fps"
    # (our config reads it from there), else Label Studio's default.
    fps = data.get("fps")
    rate = float(fps) if isinstance(fps, int | float) and fps > 0 else LABEL_STUDIO_DEFAULT_FPS
    for a_number, annotation in enumerate(item.get("annotations") or [], start=1):
        if not isinstance(annotation, Mapping) or annotation.get("was_cancelled"):
            continue
        annotator = _annotator(annotation.get("completed_by"))
        for result in annotation.get("result") or []:
            meta = result.get("meta") if isinstance(result, Mapping) else None
            if isinstance(meta, Mapping) and str(meta.get("annotator") or "").strip():
                annotator = str(meta["annotator"]).strip()  # ours, kept through Label Studio
                break
        spans: dict[str, tuple[int, int]] = {}
        texts: dict[str, list[str]] = {}
        for result in annotation.get("result") or []:
            if not isinstance(result, Mapping):
                continue
            raw = result.get("value")
            value: Mapping[str, Any] = raw if isinstance(raw, Mapping) else {}
            region_id = str(result.get("id", ""))
            if result.get("type") == "timelinelabels":
                ranges = value.get("ranges") or []
                if ranges and isinstance(ranges[0], Mapping):
                    try:
                        start, end = int(ranges[0]["start"]), int(ranges[0]["end"])
                    except (KeyError, TypeError, ValueError):
                        parsed.refused.append(Refusal(where, f"region {region_id}: bad range"))
                        continue
                    spans[region_id] = (start - 1, end)
            elif result.get("type") == "textarea":
                texts.setdefault(region_id, []).extend(
                    str(t) for t in value.get("text") or [] if str(t).strip()
                )
        for region_id, sentences in texts.items():
            region_where = f"{where} annotation {a_number} region {region_id}"
            if region_id not in spans:
                parsed.refused.append(Refusal(region_where, "text without a timeline region"))
                continue
            start, end = spans[region_id]
            if start < 0 or end <= start:
                parsed.refused.append(Refusal(region_where, f"frames {start + 1}-{end} are empty"))
                continue
            for sentence in sentences:
                parsed.sentences.append(
                    ImportedSentence(
                        clip=clip,
                        sentence=" ".join(sentence.split()),
                        annotator=annotator,
                        where=region_where,
                        start_s=start / rate,
                        end_s=end / rate,
                    )
                )
