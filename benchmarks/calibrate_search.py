"""Search the shake simulator's constants against FleX on the fit half: Optuna's TPE sampler, logged and resumable.

Each candidate is one ``bench_calibrate.py --half fit --sim-only`` run (a grasp subsample per file, ``--trials``
runs per grasp). The objective is the fit half's pooled accuracy, less 0.5 x the largest shortfall of a
category below its majority baseline (every category should beat its own baseline). Every finished candidate
is one JSON line in ``--log``; a rerun with the same log first replays those lines into the study, so an
interrupted search resumes where it stopped and nothing is evaluated twice. The check half is never looked at
here: quote it with ``bench_calibrate.py --half check`` for the chosen constants.

    python benchmarks/calibrate_search.py --log search.jsonl [--candidates 150] [--num 50] [--trials 1]
    python benchmarks/calibrate_search.py --space local --log local.jsonl [--candidates 40] [--num 100]
    python benchmarks/calibrate_search.py --space local2 --log local2.jsonl [--candidates 70] [--num 100]

``--space global`` (the default) searches the FleX-protocol switches and the constants over wide ranges;
``--space local`` searches today's model family only (the drive kept on at a grip in newtons, the object's
contact normals, the friction creep, the slow closing and the short, gentle shake) around the defaults, whose
measurement is its first candidate; ``--space local2`` the same around the defaults since the thirteenth session,
with the closing's length (``close_margin``) and the fingers' collision margin (``finger_margin``) searched too. A log holds one space's candidates (each line names its space).

Needs ``optuna`` (``pip install optuna``; a benchmark's dependency, not the package's).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def space(trial) -> dict:
    """One candidate: the FleX-protocol switches and the constants, with the ranges searched (``close_speed``
    down to FleX's 0.02 m/s and ``contact_depth`` down to 30 micrometres since the 65th candidate: the best so
    far sat on the old lower bounds, 0.05 m/s and 0.1 mm)."""
    c = {
        "squeeze": trial.suggest_categorical("squeeze", ["until_grip", "motor"]),
        "rotation_amplitude": trial.suggest_float("rotation_amplitude", 0.05, 1.0),
        "shake_amplitude": trial.suggest_float("shake_amplitude", 0.005, 0.06),
        "shake_frequency": trial.suggest_float("shake_frequency", 1.0, 5.0),
        "finger_edge_radius": trial.suggest_float("finger_edge_radius", 0.001, 0.006),
        "close_speed": trial.suggest_float("close_speed", 0.015, 0.4, log=True),
        "contact_depth": trial.suggest_float("contact_depth", 3e-5, 1e-3, log=True),
        "contact_friction": trial.suggest_float("contact_friction", 0.5, 7.0, log=True),
        "finger_margin": trial.suggest_float("finger_margin", 0.0, 0.002),
    }
    # the contact normal (since the 157th candidate; the 156 before it were measured with the box faces' normals,
    # and replay as "hand")
    c["contact_normal"] = trial.suggest_categorical("contact_normal", ["hand", "object"])
    if c["contact_normal"] == "object":
        c["object_normal_max_tilt"] = trial.suggest_float("object_normal_max_tilt", 0.5, 1.4)
    # friction creep (since the 260th candidate; the 259 before it were measured without, and replay as "none")
    if trial.suggest_categorical("creep", ["none", "on"]) == "on":
        c["friction_creep_time"] = trial.suggest_float("friction_creep_time", 0.05, 2.0, log=True)
    else:
        c["friction_creep_time"] = None  # not the default since the eighth session, so explicit
    if trial.suggest_categorical("pivot", ["grasp_centre", "hand_origin"]) == "hand_origin":
        c["rotation_pivot"] = 0.0  # FleX's Grasping scene: the hand's base joint turns about its own origin
    else:
        c["rotation_pivot"] = None  # not the default since the ninth session, so explicit
    # not searched: held where every logged candidate was measured (the default until the ninth session)
    c["close_margin"] = 1.25
    if trial.suggest_categorical("grip", ["newtons", "per_kg"]) == "newtons":
        c["grip_force"] = trial.suggest_float("grip_force", 0.3, 10.0, log=True)
        c["max_grip_acceleration"] = trial.suggest_float("max_grip_acceleration", 100.0, 1000.0, log=True)
    else:  # the grip per kilogram (grip_force=None; the default until the sixth session, so explicit since)
        c["grip_force"] = None
        c["grip_acceleration"] = trial.suggest_float("grip_acceleration", 10.0, 300.0, log=True)
    return c


#: ``--space local``: (name, low, high, log scale) of each constant searched around today's defaults; every other
#: field keeps its default. ``shake_scale`` multiplies both shake amplitudes of :data:`SHAKE_REFERENCE`.
LOCAL = [
    ("close_speed", 0.02, 0.12, True),
    ("friction_creep_time", 0.02, 0.4, True),
    ("friction_creep_power", 0.0, 2.0, False),
    ("grip_force", 0.5, 3.0, True),
    ("contact_depth", 5e-5, 4e-4, True),
    ("contact_friction", 0.7, 3.0, True),
    ("contact_damping", 0.15, 1.0, False),
    ("object_normal_max_tilt", 0.8, 1.25, False),
    ("finger_edge_radius", 0.001, 0.004, False),
    ("shake_scale", 0.5, 4.0, True),
]


#: the shake amplitudes ``shake_scale`` multiplies: FleX's peak accelerations at 2 Hz (5 mm, 0.049 rad; the defaults
#: when the local log began)
SHAKE_REFERENCE = (0.005, 0.049)


#: ``--space local2`` (thirteenth to fifteenth sessions' defaults as its centre): the fields of :data:`LOCAL` that
#: still move, with ranges about today's values, and the fields measured alone since (the closing's length, the
#: fingers' collision margin), all searched together. ``shake_scale`` multiplies :data:`SHAKE_REFERENCE2`.
LOCAL2 = [
    ("close_speed", 0.015, 0.06, True),
    ("close_margin", 0.7, 1.1, False),
    ("friction_creep_time", 0.01, 0.15, True),
    ("friction_creep_power", 0.0, 2.0, False),
    ("grip_force", 0.5, 2.5, True),
    ("contact_depth", 6e-5, 2e-4, True),
    ("friction_scale", 0.55, 1.0, False),
    ("contact_damping", 0.15, 0.5, False),
    ("object_normal_max_tilt", 0.55, 0.85, False),
    ("finger_margin", 0.0, 0.0015, False),
    ("shake_scale", 0.4, 2.5, True),
]

#: the shake amplitudes of the defaults since the twelfth session (3.2 mm, 0.031 rad at 2 Hz)
SHAKE_REFERENCE2 = (0.0032, 0.031)

#: each local space: its constants, the amplitudes ``shake_scale`` multiplies, and the fields every candidate sets
LOCAL_SPACES = {
    "local": (LOCAL, SHAKE_REFERENCE, {"friction_scale": 1.0}),  # contact_friction is the coefficient itself
    "local2": (LOCAL2, SHAKE_REFERENCE2, {}),
}


def local_space(trial, name: str = "local") -> dict:
    """One candidate of a local space (``--space local`` or ``local2``), as ``ShakeConfig`` overrides."""
    fields, reference, fixed = LOCAL_SPACES[name]
    c = {field: trial.suggest_float(field, lo, hi, log=log) for field, lo, hi, log in fields}
    scale = c.pop("shake_scale")
    c["shake_amplitude"], c["rotation_amplitude"] = reference[0] * scale, reference[1] * scale
    c.update(fixed)
    return c


def local_defaults(name: str = "local") -> dict:
    """Today's defaults as a local space's candidate parameters (enqueued first)."""
    from sim import ShakeConfig

    fields, reference, _ = LOCAL_SPACES[name]
    d = ShakeConfig()
    out = {field: (d.shake_amplitude / reference[0] if field == "shake_scale" else getattr(d, field)) for field, *_ in fields}
    if "contact_friction" in out:  # the coefficient itself (the candidates set friction_scale=1), scaled
        out["contact_friction"] = (1.0 if d.contact_friction is None else d.contact_friction) * d.friction_scale
    return out


def evaluate(overrides: dict, num: int, trials: int, sources: list[str]) -> dict:
    """Run ``bench_calibrate.py`` on the fit half with ``overrides``; its JSON report (without per-file data)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r.json"
        cmd = [sys.executable, str(HERE / "bench_calibrate.py"), *sources, "--half", "fit", "--sim-only", "--quiet",
               "--num", str(num), "--trials", str(trials), "--json", str(out)]
        cmd += [a for k, v in overrides.items() for a in ("--set", f"{k}={v}")]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        report = json.loads(out.read_text())
    report.pop("files")
    return report


def objective_of(report: dict) -> float:
    fit = report["halves"]["fit"]
    short = max([0.0] + [v["majority"] - v["accuracy"] for c, v in fit.items() if c != "pooled"])
    return fit["pooled"]["accuracy"] - 0.5 * short


def main() -> None:
    import optuna

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sources", nargs="*", help="passed to bench_calibrate.py (default: its default set)")
    p.add_argument("--log", required=True, help="JSON-lines log (appended; resumes)")
    p.add_argument("--candidates", type=int, default=150, help="candidates in all, those in the log included")
    p.add_argument("--num", type=int, default=50)
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--enqueue-object", type=int, default=0, metavar="K",
                   help="first measure the K best logged candidates again with the object's normals (contact_normal='object', "
                        "60 degrees), unless the log has them: the replayed candidates all used the box faces' normals, so the "
                        "sampler has no measurement of the object's")
    p.add_argument("--enqueue-creep", type=int, default=0, metavar="K",
                   help="first measure the K best logged candidates again with the friction creep on (0.3 s), unless the log "
                        "has them: the replayed candidates were all measured without it")
    p.add_argument("--space", choices=("global", "local", "local2"), default="global",
                   help="global: the FleX switches and wide ranges; local: today's model family around the twelfth session's "
                        "defaults; local2: around today's, with the closing's length and the fingers' margin")
    args = p.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=args.seed))
    log = Path(args.log)
    done = [json.loads(line) for line in log.read_text().splitlines() if line.strip()] if log.exists() else []
    other = {r.get("space", "global") for r in done} - {args.space}
    if other:
        sys.exit(f"{log}: its candidates were searched in --space {other.pop()}, not {args.space}: use another log")
    if args.space in LOCAL_SPACES:
        _local_search(study, done, log, args)
        return
    for r in done:  # replay: the sampler learns from what was already measured
        params = {"contact_normal": "hand", "creep": "none", **r["params"]}  # logged before these were searched
        study.add_trial(optuna.trial.create_trial(params=params, distributions=_distributions(params), value=r["objective"]))
    logged = [{"creep": "none", **r["params"]} for r in done]
    best = sorted(done, key=lambda r: r["objective"], reverse=True)
    again = [{"creep": "none", **r["params"], "contact_normal": "object", "object_normal_max_tilt": 1.0471975511965976}
             for r in best[: args.enqueue_object]]
    again += [{**r["params"], "creep": "on", "friction_creep_time": 0.3} for r in best[: args.enqueue_creep]]
    for params in again:
        if params not in logged:
            study.enqueue_trial(params)
            logged.append(params)
    waiting = optuna.trial.TrialState.WAITING
    while sum(t.state != waiting for t in study.trials) < args.candidates:  # enqueued ones count once measured
        trial = study.ask()
        _measure(study, trial, space(trial), args, log, done, {})
    _report_best(done)


def _measure(study, trial, cand: dict, args, log: Path, done: list[dict], extra: dict) -> None:
    """One candidate: run it, tell the study, append its line (with ``extra``) to the log and to ``done``."""
    import optuna

    try:
        rep = evaluate(cand, args.num, args.trials, args.sources)
    except subprocess.CalledProcessError as e:
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        print(f"{cand}: failed ({e})", flush=True)
        return
    value = objective_of(rep)
    study.tell(trial, value)
    rep.update(**extra, overrides=cand, params=trial.params, objective=value)
    with log.open("a") as f:
        f.write(json.dumps(rep) + "\n")
    done.append(rep)
    _report_candidate(len(done), cand, value, rep)


def _local_search(study, done: list[dict], log: Path, args) -> None:
    """A local space: replay the log, measure the defaults first unless logged, then sample."""
    import optuna
    import optuna.distributions as D

    dists = {name: D.FloatDistribution(lo, hi, log=lg) for name, lo, hi, lg in LOCAL_SPACES[args.space][0]}
    for r in done:
        study.add_trial(optuna.trial.create_trial(params=r["params"], distributions=dists, value=r["objective"]))
    if not done:
        study.enqueue_trial(local_defaults(args.space))
    while len(done) < args.candidates:
        trial = study.ask()
        _measure(study, trial, local_space(trial, args.space), args, log, done, {"space": args.space})
    _report_best(done)


def _report_candidate(i: int, cand: dict, value: float, rep: dict) -> None:
    fit = rep["halves"]["fit"]
    cats = " ".join(f"{c} {v['accuracy']:.3f}" for c, v in fit.items() if c != "pooled")
    pooled = fit["pooled"]
    print(f"[{i}] {cand}: objective {value:.3f} acc {pooled['accuracy']:.3f} P {pooled['precision']:.3f} "
          f"R {pooled['recall']:.3f} ({cats}) {rep.get('grasps_per_second', float('nan')):.1f} grasps/s", flush=True)


def _report_best(done: list[dict]) -> None:
    ranked = sorted(done, key=lambda r: r["objective"], reverse=True)
    for r in ranked[:5]:
        fit = r["halves"]["fit"]
        cats = "  ".join(f"{c} {v['accuracy']:.3f}/{v['majority']:.3f}" for c, v in fit.items() if c != "pooled")
        print(f"best: {r['overrides']}: objective {r['objective']:.3f} pooled acc {fit['pooled']['accuracy']:.3f}; category acc/majority {cats}")


def _distributions(params: dict) -> dict:
    """Optuna's distributions of a logged candidate's parameters: the ranges of :func:`space`."""
    import optuna.distributions as D

    table = {
        "squeeze": D.CategoricalDistribution(["until_grip", "motor"]),
        "rotation_amplitude": D.FloatDistribution(0.05, 1.0),
        "shake_amplitude": D.FloatDistribution(0.005, 0.06),
        "shake_frequency": D.FloatDistribution(1.0, 5.0),
        "finger_edge_radius": D.FloatDistribution(0.001, 0.006),
        "close_speed": D.FloatDistribution(0.015, 0.4, log=True),
        "contact_depth": D.FloatDistribution(3e-5, 1e-3, log=True),
        "contact_friction": D.FloatDistribution(0.5, 7.0, log=True),
        "finger_margin": D.FloatDistribution(0.0, 0.002),
        "grip": D.CategoricalDistribution(["newtons", "per_kg"]),
        "pivot": D.CategoricalDistribution(["grasp_centre", "hand_origin"]),
        "grip_force": D.FloatDistribution(0.3, 10.0, log=True),
        "max_grip_acceleration": D.FloatDistribution(100.0, 1000.0, log=True),
        "grip_acceleration": D.FloatDistribution(10.0, 300.0, log=True),
        "contact_normal": D.CategoricalDistribution(["hand", "object"]),
        "object_normal_max_tilt": D.FloatDistribution(0.5, 1.4),
        "creep": D.CategoricalDistribution(["none", "on"]),
        "friction_creep_time": D.FloatDistribution(0.05, 2.0, log=True),
    }
    return {k: table[k] for k in params}


if __name__ == "__main__":
    main()
