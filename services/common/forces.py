"""The paper's force law (eq 11-12), shared by the three force arrays of the path decider.

Eq 11 is Coulomb's law, `F = k q1 q2 / r^2`, the analogy the paper starts from; eq 12 folds
`k q1 q2` into one calibration constant `c` and a sign. The depth (eq 14) and perimeter
(eq 17) repulsions and the target attraction (eq 19) are each this law with their own `c`.
"""

import numpy as np

REPULSIVE = -1.0
ATTRACTIVE = 1.0


def inverse_square_force(r, c: float, s: float):
    """Eq 12: F(r) = s * c / r^2, s = -1 repulsive, +1 attractive, c a calibration constant."""
    return s * c / np.asarray(r, dtype=float) ** 2
