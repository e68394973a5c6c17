"""Automatic choice of the parameters the paper leaves open: H_h, S_s0, S_D0.

Rule: over a deterministic grid of candidates, keep the feasible gaits (every
check of :func:`biped_gait.gait.synthesis.synthesize`, V_h1 and V_h2 optimised for
each: the synthesis passes itself in as the ``score`` of
:func:`choose_open_parameters`, so this module does not import it), find the
largest double-support margin m*, and among the candidates whose margin is
within :data:`MARGIN_TOLERANCE` of m* take the one with the lowest mechanical
cost of transport (the secondary criterion). The grid:

* H_h in :data:`HEIGHT_FRACTIONS` of the leg reach l1 + l2;
* the hip travel of a step (S_L/2) split between single support
  (S_s0 + S_D0) and double support in proportion ``f`` of the time share
  T_D / (T_S + T_D), ``f`` in :data:`DS_SHARE_FACTORS` (f = 1: constant mean speed);
* an asymmetry S_s0 - S_D0 in :data:`ASYMMETRY` times S_L/4.

Values the user gives are kept; only the 'auto' ones are searched. About 125
syntheses at a reduced validation rate: a few tenths of a second.
"""

from collections import Counter
from dataclasses import replace
import itertools
from typing import Callable, Dict, List, Tuple

from biped_gait.exceptions import InfeasibleGaitError, InvalidParameterError
from biped_gait.gait.parameters import GaitParameters
from biped_gait.model.robot import RobotModel

OPEN = ('hip_height', 'hip_offset_single', 'hip_offset_double')
HEIGHT_FRACTIONS = (0.80, 0.84, 0.88, 0.92, 0.96)
DS_SHARE_FACTORS = (0.5, 0.75, 1.0, 1.25, 1.5)
ASYMMETRY = (-0.2, -0.1, 0.0, 0.1, 0.2)
#: Margins within this distance of the best count as equally stable [m].
MARGIN_TOLERANCE = 0.005
#: Validation rate of the search's syntheses [Hz] (the final gait uses the full rate).
SEARCH_RATE = 200.0


def _offsets(p: GaitParameters) -> List[Tuple[float, float]]:
    half = p.step_length / 2
    share = p.double_support_duration / (p.single_support_duration
                                         + p.double_support_duration)
    out = []
    for f in DS_SHARE_FACTORS:
        single = half * (1.0 - min(f * share, 0.95))      # S_s0 + S_D0
        if p.hip_offset_single is None and p.hip_offset_double is None:
            out += [(single / 2 + a * half / 2, single / 2 - a * half / 2) for a in ASYMMETRY]
        elif p.hip_offset_single is None:
            out.append((single - p.hip_offset_double, p.hip_offset_double))
        elif p.hip_offset_double is None:
            out.append((p.hip_offset_single, single - p.hip_offset_single))
    return out or [(p.hip_offset_single, p.hip_offset_double)]


def candidates(p: GaitParameters, robot: RobotModel) -> List[Dict[str, float]]:
    """The grid of values for the parameters of ``p`` that are 'auto' (None)."""
    heights = ([f * robot.leg_reach for f in HEIGHT_FRACTIONS] if p.hip_height is None
               else [p.hip_height])
    out = []
    for h, (s_s0, s_d0) in itertools.product(heights, _offsets(p)):
        values = {'hip_height': h, 'hip_offset_single': s_s0, 'hip_offset_double': s_d0}
        out.append({k: v for k, v in values.items() if getattr(p, k) is None})
    return out


#: What a candidate scores: its parameters -> (DS stability margin [m], mechanical cost
#: of transport [-]); raises InvalidParameterError when the candidate is infeasible.
Score = Callable[[GaitParameters], Tuple[float, float]]


def choose_open_parameters(p: GaitParameters, robot: RobotModel,
                           score: Score) -> Dict[str, float]:
    """Values for the 'auto' members of H_h, S_s0, S_D0 by the rule above.

    Args:
        p: the parameters; the members of :data:`OPEN` that are None are chosen.
        robot: the robot (its leg reach scales the H_h grid).
        score: synthesises one candidate (at :data:`SEARCH_RATE`) and returns its
            (margin, cost of transport), see :data:`Score`.

    Raises:
        InfeasibleGaitError: no candidate gives a feasible gait.
    """
    scored = []
    failures: List[InvalidParameterError] = []
    for values in candidates(p, robot):
        try:
            margin, cost = score(replace(p, **values))
        except InvalidParameterError as err:
            failures.append(err)
            continue
        scored.append((margin, cost, values))
    if not scored:
        names = [n for n in OPEN if getattr(p, n) is None]
        common = Counter(err.condition for err in failures).most_common(1)
        why = ''
        if common:
            example = next(e for e in failures if e.condition == common[0][0])
            names += [n for n in example.parameters if n not in names]
            why = f' (most candidates fail: {example.condition})'
        raise InfeasibleGaitError(names, 'no automatic choice gives a feasible gait' + why)
    best = max(s[0] for s in scored)
    near = [s for s in scored if s[0] >= best - MARGIN_TOLERANCE]
    return min(near, key=lambda s: (s[1], -s[0]))[2]
