"""Helpers shared by the signal tests: score detections against a stream's ground truth."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class DetectionScore:
    n_truth: int
    missed: int
    split: int
    merged: int
    spurious: int

    @property
    def recall(self) -> float:
        return 1.0 - self.missed / self.n_truth if self.n_truth else 1.0


def score_detections(truth, bursts) -> DetectionScore:
    """Match bursts to transits by overlap of the burst core with the transit's samples."""
    hits = [[i for i, b in enumerate(bursts) if b.core_start < t.stop and b.core_stop > t.start] for t in truth]
    owners: dict[int, list[int]] = {}
    for k, h in enumerate(hits):
        for i in h:
            owners.setdefault(i, []).append(k)
    return DetectionScore(
        n_truth=len(truth),
        missed=sum(1 for h in hits if not h),
        split=sum(1 for h in hits if len(h) > 1),
        merged=sum(1 for v in owners.values() if len(v) > 1),
        spurious=sum(1 for i in range(len(bursts)) if i not in owners),
    )
