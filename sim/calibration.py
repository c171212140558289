"""Labels calibrated to reference data: a gradient-boosted model from a grasp's geometry (and optionally the
shake simulator's outcomes) to the probability that a reference labeller (FleX, another simulator, a robot)
holds the object.

The model is fitted by LightGBM and stored as one JSON file: the format name and version, the features'
definition (:data:`labels.features.FEATURES_VERSION` and names), the simulator inputs and the simulator
configuration they were made with, the decision threshold, a description of the reference data, and
LightGBM's own text model. Loading parses text only; nothing in the file is executed (no pickle).

Calibrated labels are written under their own source, :data:`SOURCE` (``grasps/qualities/calibrated/``):
``object_in_gripper`` (int64, 0/1) and ``success_probability`` (float64). The physics labels (source
``warp``) stay as they are.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from labels.atomic import atomic_output
from labels.features import FEATURE_NAMES, FEATURES_VERSION, grasp_features
from labels.gripper import Gripper

__all__ = [
    "SOURCE",
    "FORMAT",
    "FORMAT_VERSION",
    "SIM_INPUTS",
    "CalibrationError",
    "CalibrationModel",
    "model_inputs",
    "fit_calibration",
    "calibrated_qualities",
]

log = logging.getLogger(__name__)

#: The label source calibrated labels are written under.
SOURCE = "calibrated"
#: The model file's format name and version.
FORMAT = "scenegen-calibration"
FORMAT_VERSION = 1
#: The simulator's quality arrays a model may take as inputs (source ``warp``).
SIM_INPUTS = (
    "success_fraction",
    "object_motion_during_closing_linear",
    "object_motion_during_closing_angular",
    "object_motion_during_shaking_linear",
    "object_motion_during_shaking_angular",
)

#: LightGBM's settings for the fit: small trees, strong leaves (tens of objects, thousands of grasps each),
#: row and column subsampling; seeded and deterministic. Chosen by 4-fold cross-validation over the objects
#: of the FleX set's fit half (accuracy 0.879; 15 leaves of 100: 0.878, 7 of 400: 0.868, 63 of 200: 0.881).
_LGB_PARAMS = {
    "objective": "binary",
    "learning_rate": 0.05,
    "num_leaves": 31,
    "min_data_in_leaf": 200,
    "feature_fraction": 0.8,
    "bagging_fraction": 0.8,
    "bagging_freq": 1,
    "lambda_l2": 1.0,
    "verbose": -1,
    "deterministic": True,
    "force_row_wise": True,
}


class CalibrationError(ValueError):
    """A calibration model file that cannot be used, or calibration inputs that do not fit it."""


def _lightgbm():
    try:
        import lightgbm
    except ImportError as e:  # pragma: no cover - a declared dependency
        raise ImportError("label calibration needs LightGBM: pip install lightgbm") from e
    return lightgbm


@dataclass(frozen=True)
class CalibrationModel:
    """A fitted calibration: geometric features (plus simulator outcomes) -> reference success probability.

    Attributes:
        features: the geometric feature names, in input order (:data:`labels.features.FEATURE_NAMES`).
        features_version: :data:`labels.features.FEATURES_VERSION` at fit time.
        sim_inputs: the simulator qualities appended to the features (a subset of :data:`SIM_INPUTS`, in
            order); empty: geometry only, no simulation needed to apply it.
        sim_config: the ``ShakeConfig`` fields the simulator inputs were made with (None without them).
        hand: the gripper's name and collision model the features were computed for (e.g. ``panda/mesh``).
        threshold: ``object_in_gripper`` is 1 where the probability is at least this.
        reference: what the model was fitted on: source, metric, files, grasps, positive rate.
        booster: LightGBM's text model.
    """

    features: tuple[str, ...]
    features_version: int
    sim_inputs: tuple[str, ...]
    sim_config: dict | None
    hand: str
    threshold: float
    reference: dict
    booster: str = field(repr=False)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(self.features) + tuple(f"sim_{k}" for k in self.sim_inputs)

    def _booster(self):
        cache = self.__dict__.get("_cached_booster")
        if cache is None:
            cache = _lightgbm().Booster(model_str=self.booster)
            object.__setattr__(self, "_cached_booster", cache)
        return cache

    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """``(N,)`` success probabilities from ``(N, len(input_names))`` inputs (:func:`model_inputs`)."""
        x = np.asarray(inputs, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != len(self.input_names):
            raise CalibrationError(f"calibration inputs of shape {x.shape}, the model takes (N, {len(self.input_names)})")
        if len(x) == 0:
            return np.zeros(0)
        return np.asarray(self._booster().predict(x, num_threads=_threads()), dtype=np.float64)

    def to_json(self) -> dict:
        return {"format": FORMAT, "format_version": FORMAT_VERSION, **dataclasses.asdict(self),
                "features": list(self.features), "sim_inputs": list(self.sim_inputs)}

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model as JSON, atomically."""
        with atomic_output(path) as tmp:
            Path(tmp).write_text(json.dumps(self.to_json(), indent=1))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> CalibrationModel:
        """Read a model file, checking its format, version and features' definition.

        Raises:
            CalibrationError: naming the file and the problem.
        """
        path = Path(path)
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise CalibrationError(f"{path}: no such calibration model file") from None
        except IsADirectoryError:
            raise CalibrationError(f"{path}: is a folder, not a calibration model file") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise CalibrationError(f"{path}: not a calibration model (not JSON: {e})") from None
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise CalibrationError(f"{path}: not a calibration model (format is not {FORMAT!r})")
        if d.get("format_version") != FORMAT_VERSION:
            raise CalibrationError(f"{path}: calibration format version {d.get('format_version')!r}; this scenegen reads {FORMAT_VERSION}")
        if d.get("features_version") != FEATURES_VERSION or tuple(d.get("features", ())) != FEATURE_NAMES:
            raise CalibrationError(
                f"{path}: fitted on features version {d.get('features_version')!r}; this scenegen computes version "
                f"{FEATURES_VERSION}: fit it again with `scenegen calibrate`"
            )
        bad = [k for k in d.get("sim_inputs", ()) if k not in SIM_INPUTS]
        if bad:
            raise CalibrationError(f"{path}: unknown simulator inputs {bad}")
        if d.get("sim_inputs"):
            from dataclasses import asdict

            from sim.config import ADDED_FIELDS, ShakeConfig

            # the protocol the outcomes came from (a field the record predates: the value it stood for); the vote's
            # settings and the speed-only ones may differ
            fitted = {**ADDED_FIELDS, **(d.get("sim_config") or {})}
            changed = [f"{k}={fitted[k]!r} (now {v!r})" for k, v in asdict(ShakeConfig()).items()
                       if k in fitted and k not in _VOTE_FIELDS and fitted[k] != v]
            if changed:
                raise CalibrationError(
                    f"{path}: fitted on the outcomes of a simulator with {', '.join(changed)}, whose outcomes differ "
                    "from this scenegen's: fit it again with `scenegen calibrate --sim`"
                )
        try:
            model = cls(
                features=tuple(d["features"]),
                features_version=int(d["features_version"]),
                sim_inputs=tuple(d["sim_inputs"]),
                sim_config=d.get("sim_config"),
                hand=str(d["hand"]),
                threshold=float(d["threshold"]),
                reference=dict(d.get("reference", {})),
                booster=str(d["booster"]),
            )
            model._booster()
        except (KeyError, TypeError, ValueError) as e:
            raise CalibrationError(f"{path}: calibration model is incomplete or damaged ({e.__class__.__name__}: {e})") from None
        except Exception as e:  # LightGBM's own error for a damaged model text
            if e.__class__.__name__ == "LightGBMError":
                raise CalibrationError(f"{path}: calibration model's booster is damaged ({e})") from None
            raise
        return model


#: ShakeConfig fields of the vote and of speed alone, which a model's simulator inputs may differ in
_VOTE_FIELDS = ("trials", "success_threshold", "trial_variation", "firm_hold_rotation", "firm_hold_translation",
                "trial_position_sigma", "trial_rotation_sigma", "seed",
                "skip_distance")


def _threads() -> int:
    """LightGBM threads: OMP_NUM_THREADS where set (scenegen's worker processes set 1), else every core."""
    try:
        return max(1, int(os.environ["OMP_NUM_THREADS"]))
    except (KeyError, ValueError):
        return os.cpu_count() or 1


def model_inputs(features: np.ndarray, sim_qualities: dict | None, sim_inputs: tuple[str, ...]) -> np.ndarray:
    """``(N, F + S)`` model inputs: ``(N, F)`` geometric features and the ``S`` simulator qualities named.

    Raises:
        CalibrationError: a simulator input is missing.
    """
    cols = [np.asarray(features, dtype=np.float64)]
    for k in sim_inputs:
        if sim_qualities is None or k not in sim_qualities:
            raise CalibrationError(f"the calibration model takes the simulator's {k!r}, which was not given")
        cols.append(np.asarray(sim_qualities[k], dtype=np.float64).reshape(-1, 1))
    return np.concatenate(cols, axis=1)


def fit_calibration(
    inputs: np.ndarray,
    labels: np.ndarray,
    *,
    sim_inputs: tuple[str, ...] = (),
    sim_config: dict | None = None,
    hand: str,
    reference: dict,
    seed: int = 0,
    rounds: int = 300,
    threshold: float = 0.5,
) -> CalibrationModel:
    """Fit a calibration model.

    Args:
        inputs: ``(N, F + S)`` from :func:`model_inputs`.
        labels: ``(N,)`` reference outcomes (nonzero: success).
        sim_inputs, sim_config, hand, reference, threshold: recorded in the model (see :class:`CalibrationModel`).
        seed: LightGBM's seed (row and column subsampling).
        rounds: boosting rounds.
    """
    lgb = _lightgbm()
    x = np.asarray(inputs, dtype=np.float64)
    y = (np.asarray(labels) > 0).astype(np.float64)
    if len(x) != len(y) or len(y) == 0:
        raise CalibrationError(f"calibration needs as many labels as inputs, and some: {len(x)} inputs, {len(y)} labels")
    if y.min() == y.max():
        raise CalibrationError(f"every reference label is {'a success' if y[0] else 'a failure'}: nothing to calibrate against")
    names = list(FEATURE_NAMES) + [f"sim_{k}" for k in sim_inputs]
    params = dict(_LGB_PARAMS, seed=int(seed) % (2**31), num_threads=_threads())
    booster = lgb.train(params, lgb.Dataset(x, y, feature_name=names, free_raw_data=True), num_boost_round=rounds)
    return CalibrationModel(
        features=FEATURE_NAMES,
        features_version=FEATURES_VERSION,
        sim_inputs=tuple(sim_inputs),
        sim_config=sim_config,
        hand=hand,
        threshold=float(threshold),
        reference=dict(reference, grasps=int(len(y)), positive_rate=float(y.mean())),
        booster=booster.model_to_string(),
    )


def calibrated_qualities(
    model: CalibrationModel,
    mesh,
    transforms: np.ndarray,
    gripper: Gripper,
    *,
    mass: float,
    com: np.ndarray,
    inertia: np.ndarray,
    sim_qualities: dict | None = None,
) -> dict[str, np.ndarray]:
    """Calibrated labels of grasps on one object (source :data:`SOURCE`).

    Args:
        model: the calibration.
        mesh, transforms, gripper, mass, com, inertia: as :func:`labels.features.grasp_features`
            (``transforms`` ``(N, 4, 4)``).
        sim_qualities: the simulator's qualities of the same grasps (source ``warp``), if the model takes any.

    Returns:
        ``{"object_in_gripper": (N,) int64, "success_probability": (N,) float64}``.
    """
    if gripper.hand_model != model.hand:
        log.warning("calibration fitted for hand %s, applied to %s", model.hand, gripper.hand_model)
    feats = grasp_features(mesh, transforms, gripper, mass=mass, com=com, inertia=inertia)
    p = model.predict(model_inputs(feats, sim_qualities, model.sim_inputs))
    if sim_qualities is not None and "non_finite" in sim_qualities and model.sim_inputs:
        p = np.where(np.asarray(sim_qualities["non_finite"]) > 0, 0.0, p)
    return {"object_in_gripper": (p >= model.threshold).astype(np.int64), "success_probability": p}
