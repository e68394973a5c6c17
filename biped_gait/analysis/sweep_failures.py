"""The failure labels of a parameter map: what failed in a cell, how it is matched, its colour.

An infeasible cell of a :func:`~biped_gait.analysis.sweep.sweep` map gets one
short, stable label (the CSV ``failure`` column, the PNG legend) for the
condition :func:`~biped_gait.gait.synthesis.synthesize` or
:class:`~biped_gait.gait.parameters.GaitParameters` reported violated:
:data:`FAILURE_CATEGORIES` lists every label once, in matching order, with the
fragments of :attr:`~biped_gait.exceptions.InvalidParameterError.condition` that
select it and its colour in the PNG; :func:`classify_failure` applies them.
"""

from typing import NamedTuple, Tuple

from biped_gait.exceptions import InvalidParameterError


class FailureCategory(NamedTuple):
    """One label of the map's failing regions.

    Attributes:
        label: short, stable label (CSV ``failure`` column, PNG legend).
        description: what failed, in words.
        fragments: substrings of :attr:`InvalidParameterError.condition` that select
            this category (first category with a matching fragment wins).
        colour: matplotlib colour of the region in the PNG.
    """

    label: str
    description: str
    fragments: Tuple[str, ...]
    colour: str


#: Every failure label, in matching order (the one place that lists them).
FAILURE_CATEGORIES: Tuple[FailureCategory, ...] = (
    FailureCategory('T_m', '|S_m| < S_L/2 needed for 0 < T_m < T_S (eq 4)',
                    ('T_m',), '#ff7f00'),
    FailureCategory('ground', 'swing tip dips below the ground', ('below the ground',),
                    '#b15928'),
    FailureCategory('reach', 'a posture is out of the leg reach (eq 24)',
                    ('leg reach', 'hip-to-tip distance'), '#cab2d6'),
    FailureCategory('zmp_margin', 'double-support ZMP leaves the support segment',
                    ('ZMP',), '#fb9a99'),
    FailureCategory('normal_force', 'a tip in contact would pull on the ground',
                    ('normal force',), '#6a3d9a'),
    FailureCategory('friction', 'a tip would slip: |F_x/F_y| >= mu',
                    ('slip', 'F_x/F_y'), '#1f78b4'),
    FailureCategory('auto', "no 'auto' choice of H_h, S_s0, S_D0 gives a feasible gait",
                    ('automatic choice',), '#08306b'),
    FailureCategory('range', 'a value outside its limits in PARAMETER_SPECS',
                    ('must be', 'missing'), '#d9d9d9'),
    FailureCategory('other', 'any other violated condition', (), '#525252'),
)

#: Failure labels in the order of :data:`FAILURE_CATEGORIES`.
FAILURE_LABELS: Tuple[str, ...] = tuple(c.label for c in FAILURE_CATEGORIES)


def classify_failure(error: InvalidParameterError) -> str:
    """The failure label of ``error`` (one of :data:`FAILURE_LABELS`).

    Args:
        error: raised by :class:`~biped_gait.gait.parameters.GaitParameters` or by
            :func:`~biped_gait.gait.synthesis.synthesize`.

    Returns:
        The label of the first category one of whose fragments occurs in
        ``error.condition``; 'other' if none does.
    """
    condition = str(getattr(error, 'condition', error))
    for category in FAILURE_CATEGORIES:
        if any(fragment in condition for fragment in category.fragments):
            return category.label
    return 'other'
