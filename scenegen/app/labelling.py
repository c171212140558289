"""The label-grasps workflow: label ACRONYM grasp files with the shake simulator, chunk by chunk, resumable.

Each file is saved after every chunk (only the simulator's own group is rewritten; the file's other datasets
stay as they are), so a rerun resumes from the grasps still unlabelled; a file whose data is bad is reported
and the others go on. With a calibration model, the calibrated labels are written beside the simulator's.
``scenegen label-grasps`` and ``sample-grasps --label`` parse, call this, and print.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["LabelJob", "LabelReport", "label_job", "label_files"]


@dataclass
class LabelJob:
    """One grasp file to label.

    Attributes:
        path: the file.
        grasp_file: its :class:`labels.GraspFile` (its qualities are filled in place).
        asset: its object (:class:`scenegen.ObjectAsset`).
        todo: ``(K,)`` indices of the grasps still to label.
    """

    path: Path
    grasp_file: object
    asset: object
    todo: np.ndarray


@dataclass
class LabelReport:
    """What :func:`label_files` did: the lines it reported, and one error message per file that failed."""

    lines: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


def label_job(asset, grasp_file, path: Path, *, relabel: bool) -> LabelJob:
    """Prepare the simulator's quality arrays of ``grasp_file`` (unknown = -1 or NaN; all of them with
    ``relabel``) and find the grasps left to label."""
    from sim import FLOAT_QUALITY_KEYS, QUALITY_KEYS, SOURCE

    g = grasp_file.grasps
    n = len(g)
    q = g.qualities.setdefault(SOURCE, {})

    def unknown(k):
        return np.full(n, np.nan) if k in FLOAT_QUALITY_KEYS else np.full(n, -1, np.int64)

    if "object_in_gripper" not in q or relabel:
        for k in QUALITY_KEYS:
            q[k] = unknown(k)
    for k in QUALITY_KEYS:  # a file labelled by an older version may lack a newer array
        q.setdefault(k, unknown(k))
    return LabelJob(Path(path), grasp_file, asset, np.flatnonzero(np.asarray(q["object_in_gripper"]) < 0))


def label_files(
    jobs: list[LabelJob],
    *,
    device: str = "cpu",
    workers: int | None = None,
    chunk: int | None = None,
    trials: int | None = None,
    calibration=None,
    progress: Callable[[int], None] | None = None,
    line: Callable[[str], None] | None = None,
) -> LabelReport:
    """Label every job's file, chunk by chunk, saving atomically after each chunk.

    Args:
        device: the simulator's device (``cpu`` or ``cuda[:N]``).
        workers: CPU processes (default: one per core).
        chunk: grasps labelled between two saves (default 512 on CPU, 4096 on CUDA).
        trials: runs per grasp (default ``ShakeConfig.trials``).
        calibration: a :class:`sim.calibration.CalibrationModel`: also write the calibrated labels.
        progress: called with the number of grasps just labelled.
        line: called with each file's report line (its success rate, agreement with other label sources).

    Returns:
        The report. A file whose data is bad (the package's data errors, or a value the simulator refuses)
        is an error in it, and the others go on; any other exception propagates.
    """
    from labels import update_qualities
    from scenegen.app.executors import data_errors
    from sim import QUALITY_KEYS, SOURCE, ShakeConfig, agreement, shake
    from sim.calibration import SOURCE as CALIBRATED

    report = LabelReport()

    def say(text: str) -> None:
        report.lines.append(text)
        if line is not None:
            line(text)

    config = ShakeConfig() if trials is None else ShakeConfig(trials=trials)
    chunk = chunk or (512 if device == "cpu" else 4096)
    for j in jobs:
        g = j.grasp_file.grasps
        q = g.qualities[SOURCE]
        if len(j.todo) == 0:
            say(f"{j.path}: all {len(g)} grasps already labelled (use --relabel)")
            if calibration is None:
                continue  # with a calibration, the labelled file still gets its calibrated labels
        t0 = time.perf_counter()
        try:
            for s in range(0, len(j.todo), chunk):
                idx = j.todo[s : s + chunk]
                out = shake(j.asset, g.transforms[idx], config=config, device=device, workers=workers)
                for k in QUALITY_KEYS:
                    q[k][idx] = out[k]
                update_qualities(j.path, SOURCE, q)  # atomic; a rerun resumes from the unlabelled grasps
                if progress is not None:
                    progress(len(idx))
        except (*data_errors(), ValueError) as e:
            report.errors.append(str(e) if str(j.path) in str(e) else f"{j.path}: {e}")
            continue
        if calibration is not None:
            from scenegen.app.calibrate import apply_calibration

            cq = apply_calibration(calibration, j.asset, g.transforms, sim_qualities=q)
            g.qualities[CALIBRATED] = cq
            update_qualities(j.path, CALIBRATED, cq)
        ok = np.asarray(q["object_in_gripper"]) > 0
        runs = f"; mean success_fraction over {config.trials} runs {np.nanmean(q['success_fraction']):.3f}" if config.trials > 1 else ""
        text = f"labelled {len(j.todo)} grasps of {j.path} in {time.perf_counter() - t0:.1f} s: {ok.mean():.3f} succeed (source {SOURCE!r}){runs}"
        for other, metrics in g.qualities.items():  # e.g. ACRONYM's FleX labels: how far to trust ours here
            if other != SOURCE and "object_in_gripper" in metrics:
                a = agreement(q["object_in_gripper"], metrics["object_in_gripper"])
                text += f"; against {other!r} (success = positive) on {a.summary()}"
        if calibration is not None:
            cal = g.qualities[CALIBRATED]["object_in_gripper"]
            text += f"; calibrated: {np.mean(cal):.3f} succeed"
            for other, metrics in g.qualities.items():
                if other not in (SOURCE, CALIBRATED) and "object_in_gripper" in metrics:
                    text += f", against {other!r} on {agreement(cal, metrics['object_in_gripper']).summary()}"
        say(text)
    return report
