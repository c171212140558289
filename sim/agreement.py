"""Agreement of one set of success labels with another (e.g. our simulator's with ACRONYM's FleX labels)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Agreement", "agreement"]


@dataclass(frozen=True)
class Agreement:
    """Confusion counts of ``ours`` against ``reference`` (success = positive) and the usual rates."""

    n: int
    true_positive: int
    false_positive: int
    false_negative: int
    true_negative: int

    @property
    def precision(self) -> float:
        """Of the grasps we call successes, the fraction the reference calls successes (1 if we call none)."""
        called = self.true_positive + self.false_positive
        return self.true_positive / called if called else 1.0

    @property
    def recall(self) -> float:
        """Of the reference's successes, the fraction we call successes (1 if it has none)."""
        actual = self.true_positive + self.false_negative
        return self.true_positive / actual if actual else 1.0

    @property
    def accuracy(self) -> float:
        return (self.true_positive + self.true_negative) / self.n if self.n else 1.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    def summary(self) -> str:
        """One line: n, precision, recall, F1 and accuracy."""
        return (
            f"{self.n} grasps: precision {self.precision:.3f}, recall {self.recall:.3f}, "
            f"F1 {self.f1:.3f}, accuracy {self.accuracy:.3f}"
        )


def agreement(ours: np.ndarray, reference: np.ndarray) -> Agreement:
    """Compare success labels.

    Args:
        ours, reference: ``(N,)`` labels, success where > 0; entries where either is negative (unknown, as
            in a partly labelled file) are left out.
    """
    ours, reference = np.asarray(ours), np.asarray(reference)
    if ours.shape != reference.shape or ours.ndim != 1:
        raise ValueError(f"labels to compare must be two (N,) arrays, got shapes {ours.shape} and {reference.shape}")
    known = (ours >= 0) & (reference >= 0)
    o, r = ours[known] > 0, reference[known] > 0
    return Agreement(
        n=int(known.sum()),
        true_positive=int((o & r).sum()),
        false_positive=int((o & ~r).sum()),
        false_negative=int((~o & r).sum()),
        true_negative=int((~o & ~r).sum()),
    )
