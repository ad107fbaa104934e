"""Which way a hand closes: the default open (pregrasp) and closed configurations of a
hand known only from its URDF.

The plain default opens every joint at zero (clipped into its range) and closes it at
0.7 of its range from the lower limit, which fits the common convention of fingers that
curl with a positive angle from zero. Two kinds of joint break it:

- a revolute joint whose zero is its upper limit can only move down from zero, so it
  curls with a negative angle: it opens at zero and closes 0.7 of its range below (the
  plain default would close it only 0.3 of the way);
- a prismatic joint whose zero is one of its limits is moved a little into its range, the
  others held at zero: if that spreads the fingertips (their mean distance to their
  centroid grows), zero is where the jaws meet, so it opens at the other limit and closes
  0.7 of its range back toward zero.

A joint whose zero lies inside its range (an abduction joint) keeps the plain default.
"""

from __future__ import annotations

import numpy as np

CLOSED_SHARE = 0.7  # the closed configuration: this share of the range from the open end
PROBE_SHARE = 0.05  # the probe moves a jaw this share of its range
MIN_EFFECT = 1e-6  # m: a jaw that moves the fingertips' spread less says nothing


def spread(tips: np.ndarray) -> float:
    """Mean distance of fingertips (F, 3) to their centroid."""
    return float(np.linalg.norm(tips - tips.mean(0), axis=1).mean())


def default_open_and_closed(spec, joint_types: dict, fingertips=None) -> tuple[np.ndarray, np.ndarray]:
    """(pregrasp, closed) for a HandSpec built with the plain defaults (module doc);
    joint_types: {joint name: "revolute" | "prismatic" | ...} from its URDF; fingertips:
    theta (dof,) -> (F, 3) fingertip positions, needed only for prismatic joints."""
    lower = np.where(np.isfinite(spec.lower), spec.lower, 0.0)
    upper = np.where(np.isfinite(spec.upper), spec.upper, lower)
    pregrasp, closed = spec.pregrasp.copy(), spec.closed.copy()
    zero = np.clip(0.0, lower, upper)
    spread_at = None
    if fingertips is not None and len(spec.fingertip_links) >= 2:
        def spread_at(theta) -> float:
            return spread(np.asarray(fingertips(spec.couple(theta))))
    for name in spec.free_joints:
        k = spec.index(name)
        span = upper[k] - lower[k]
        at_lower, at_upper = np.isclose(zero[k], lower[k]), np.isclose(zero[k], upper[k])
        if span <= 0 or at_lower == at_upper:  # fixed, or zero strictly inside the range
            continue
        if joint_types.get(name) == "prismatic":
            if spread_at is None:
                continue
            inward = 1.0 if at_lower else -1.0
            probe = zero.copy()
            probe[k] += inward * PROBE_SHARE * span
            if spread_at(probe) - spread_at(zero) > MIN_EFFECT:  # moving in opens the jaws
                far = upper[k] if at_lower else lower[k]
                pregrasp[k], closed[k] = far, far - inward * CLOSED_SHARE * span
        elif at_upper:
            pregrasp[k], closed[k] = zero[k], zero[k] - CLOSED_SHARE * span
    return spec.couple(pregrasp), spec.couple(closed)
