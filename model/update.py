"""State change g with consideration psi (paper Eq. 3-6, SPEC §3.4).

The paper prints Delta c_1 = -psi (a_hat_2 - c_1), but its text says a positive psi is
considerate (the gap to the other's state closes) and a negative one rejects. We follow
the text, which means the opposite sign to the printed equation:

    c_1 <- clip(c_1 + psi (a_hat_2 - c_1)),   a_1 <- clip(a_1 + psi (c_hat_2 - a_1))
"""

from __future__ import annotations


def _clip(v: float) -> float:
    return -1.0 if v < -1.0 else 1.0 if v > 1.0 else v


def consider(state: tuple[float, float], estimate: tuple[float, float], psi: float) -> tuple[float, float]:
    """One tick of g: my control moves toward the other's acceptance, my acceptance toward its control."""
    c, a = state
    c_hat, a_hat = estimate
    return _clip(c + psi * (a_hat - c)), _clip(a + psi * (c_hat - a))
