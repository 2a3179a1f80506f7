"""Classification of tracks: the payload class from EO reports, and GCS control from RF.

Payload: a small Bayesian update per track over the four classes (0 safe, 1 unknown,
2 moderate, 3 dangerous), starting uniform. An EO report of class ``c`` has likelihood
``p`` for the true class ``c`` and ``(1 - p)/3`` for each other class (``p`` =
``payload_correct_prob``), so one report gives ``p`` and agreeing reports accumulate; a wrong
report (a detection given to the wrong track) is outvoted instead of overwriting the class.
Probabilities are floored at 1e-6 so that a track can always change its mind. The reported
``payload`` is the most probable class once its probability reaches ``payload_confident_prob``,
-1 (unknown) before.

The update runs as a compiled loop (``kernels.classify``, called by the tracker).

GCS control: a track that has been given an RF detection is GCS-controlled (``g = 1``) from then
on (RF sensors only hear drones flown by a GCS; the flag is kept, not decayed).
"""

from __future__ import annotations

import numpy as np

from estimator import kernels

N_CLASSES = 4
PROB_FLOOR = 1e-6


def prior(n: int) -> np.ndarray:
    """Uniform log-probabilities, (n, 4)."""
    return np.full((n, N_CLASSES), -np.log(N_CLASSES))


def log_likelihoods(correct_prob: float) -> tuple[float, float, float]:
    """``ln p`` of a correct report, ``ln (1 - p)/3`` of each wrong one, and the log floor."""
    return (float(np.log(correct_prob)), float(np.log((1.0 - correct_prob) / (N_CLASSES - 1) + 1e-300)),
            float(np.log(PROB_FLOOR)))


def payload_decision(logp: np.ndarray, confident_prob: float) -> tuple[np.ndarray, np.ndarray]:
    """``payload`` (M,) with -1 below the confidence, and the class probabilities (M, 4)."""
    prob = np.exp(logp)
    return kernels.payload_of(np.ascontiguousarray(prob, dtype=float).reshape(-1, N_CLASSES), float(confident_prob)), prob
