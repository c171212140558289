"""The seed plan: every random stream a scene uses, named, from one seed.

A scene's seed is spawned (``numpy.random.SeedSequence.spawn``) into independent child streams, one per
kind of draw. Child ``k`` of a seed is the same whatever else is drawn, so adding a stream never changes
the others, and no two kinds of draw share a stream:

====  ================  ==========================================================
 k    stream            draws
====  ================  ==========================================================
 0    ``objects``       which objects (with replacement), random sizes
 1    ``placement``     positions, orientations, yaws of the placement sampler
 2    ``support``       which support (make-dataset with several)
 3    ``cameras``       rendered camera poses
 4    ``object_count``  how many objects (make-dataset with a MIN MAX range)
====  ================  ==========================================================

Sampled grasps draw from their own seed per object (:func:`scenegen.app.pipeline.object_grasp_seed`), so an
object gets the same grasps in every scene.
"""

from __future__ import annotations

import numpy as np

__all__ = ["STREAMS", "scene_streams", "scene_stream"]

#: Stream name -> child index of the scene's seed.
STREAMS = {"objects": 0, "placement": 1, "support": 2, "cameras": 3, "object_count": 4}


def scene_stream(seed: int, name: str) -> np.random.Generator:
    """The generator of one named stream of scene seed ``seed`` (see :data:`STREAMS`)."""
    if name not in STREAMS:
        raise KeyError(f"no random stream {name!r} (have {', '.join(STREAMS)})")
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(max(STREAMS.values()) + 1)[STREAMS[name]])


def scene_streams(seed: int) -> dict[str, np.random.Generator]:
    """Every named stream of scene seed ``seed``: ``{name: Generator}``."""
    children = np.random.SeedSequence(seed).spawn(max(STREAMS.values()) + 1)
    return {name: np.random.default_rng(children[k]) for name, k in STREAMS.items()}
