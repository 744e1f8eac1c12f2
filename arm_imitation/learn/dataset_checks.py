"""Checks that a set of demo records is a sound training set, before anything is learned from it.

:func:`check_metadata` (before anything reads the metadata) and :func:`check_records` refuse,
naming the file:

* metadata fields training reads that have the wrong type (``demo_index`` an integer >= 0,
  ``episode`` and ``variant`` strings, ``q_goal``, ``goal_xy`` two finite numbers,
  ``torque_limits`` two finite numbers > 0, ``physics_timestep`` a number > 0);
* a ``shape`` in the metadata that is not one of the 30 LASA names (the shape names the default
  run folder, so it must never be ``../../x`` or an absolute path);
* a file name that disagrees with its metadata (``demo_<k>.mcap`` holds demo ``k``'s clean
  episode, ``demo_<k>_<tag>.mcap`` its episode ``tag``);
* physically implausible samples (:mod:`arm_imitation.data.plausibility`);
* a held-out episode whose arrays are identical to a training episode's (a copy would make the
  held-out scores meaningless).
"""

from __future__ import annotations

import hashlib

from arm_imitation.data.plausibility import check_record
from arm_imitation.data.recorder import parse_episode_file
from arm_imitation.errors import DatasetError, UnknownShapeError
from arm_imitation.settings import finite_numbers
from arm_imitation.task.lasa import check_shape_name

_CONTENT = ("q", "qd", "tau", "tau_expert")


def _content_hash(rec) -> str:
    h = hashlib.sha256()
    for name in _CONTENT:
        h.update(getattr(rec, name).tobytes())
    return h.hexdigest()


_METADATA_RULES = (
    ("demo_index", "an integer >= 0", lambda v: isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 10**6),
    ("episode", "a string", lambda v: isinstance(v, str)),
    ("variant", "a string", lambda v: isinstance(v, str)),
    ("q_goal", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("goal_xy", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("torque_limits", "2 finite numbers > 0", lambda v: finite_numbers(v, 2, positive=True)),
    ("physics_timestep", "a number > 0", lambda v: finite_numbers([v], 1, positive=True)),
)


def check_metadata(records, sources: list[str]) -> None:
    """DatasetError for the first record whose metadata has a field of the wrong type, or a shape
    that is not a LASA name."""
    for rec, src in zip(records, sources):
        for key, want, ok in _METADATA_RULES:
            if not ok(rec.metadata.get(key)):
                raise DatasetError(f"{src}: metadata {key} = {rec.metadata.get(key)!r:.60} (expected {want})")
        try:
            check_shape_name(rec.metadata.get("shape"))
        except UnknownShapeError as exc:
            raise DatasetError(f"{src}: metadata {exc}") from None


def check_names(records, sources: list[str]) -> None:
    """DatasetError for a file whose name disagrees with its metadata's demo_index / episode."""
    for rec, src in zip(records, sources):
        parsed = parse_episode_file(src)
        meta = (rec.metadata.get("demo_index"), rec.metadata.get("episode"))
        if parsed is None or parsed != meta:
            want = "demo_<k>.mcap or demo_<k>_<tag>.mcap" if parsed is None else f"demo {parsed[0]} {parsed[1]!r}"
            raise DatasetError(
                f"{src}: the file name says {want} but its metadata holds demo {meta[0]!r} episode {meta[1]!r}"
            )


def check_no_leak(records, sources: list[str], holdout: tuple[int, ...]) -> None:
    """DatasetError when a held-out record's arrays equal a training record's."""
    train = {}
    for rec, src in zip(records, sources):
        if int(rec.metadata["demo_index"]) not in holdout:
            train.setdefault(_content_hash(rec), src)
    for rec, src in zip(records, sources):
        if int(rec.metadata["demo_index"]) in holdout and _content_hash(rec) in train:
            raise DatasetError(
                f"held-out {src} is a copy of training {train[_content_hash(rec)]} (identical q, qd, tau, "
                "tau_expert): the held-out scores would measure nothing"
            )


def check_records(records, sources: list[str], plant, holdout: tuple[int, ...], file_names: bool) -> None:
    """The checks that follow :func:`check_metadata`; ``file_names``: ``sources`` are the files' names."""
    if file_names:
        check_names(records, sources)
    for rec, src in zip(records, sources):
        check_record(rec, plant, src)
    check_no_leak(records, sources, holdout)
