"""The PNG picture of a parameter map (matplotlib Agg, no display needed).

:func:`draw_map` draws a :class:`~biped_gait.analysis.sweep.SweepResult` (any
object with the attributes of :class:`SweepMap`): the double-support stability
margin [m] as a colour map over the feasible cells, the failing cells coloured by
their category of :data:`~biped_gait.analysis.sweep_failures.FAILURE_CATEGORIES`
(legend with cell counts), the base gait's point as a star and the best margin
as a circle; the axes are labelled by :func:`axis_label` (name, the paper's
symbol, unit).
"""

from pathlib import Path
from typing import Any, Dict, List, Optional, Protocol, Tuple, Union

import numpy as np

from biped_gait.analysis.sweep_failures import FAILURE_CATEGORIES, FAILURE_LABELS
from biped_gait.gait.parameters import GaitParameters, PARAMETER_SPECS


class SweepMap(Protocol):
    """What :func:`draw_map` reads of a map (see :class:`~biped_gait.analysis.sweep.SweepResult`).

    Grids have shape (len(y_values), len(x_values)).
    """

    x_name: str
    y_name: str
    x_values: np.ndarray
    y_values: np.ndarray
    feasible: np.ndarray
    margin: np.ndarray
    failure: np.ndarray
    base: GaitParameters
    robot: str
    elapsed: float

    @property
    def shape(self) -> Tuple[int, int]:
        """(number of y values, number of x values)."""

    @property
    def feasible_fraction(self) -> float:
        """Fraction of feasible cells [-]."""

    def best(self) -> Optional[Tuple[float, float, float]]:
        """(margin [m], x, y) of the feasible cell with the largest margin, or None."""

    def failure_counts(self) -> Dict[str, int]:
        """Failure label -> number of cells, for the labels that occur."""


def draw_map(result: SweepMap, path: Union[str, Path], dpi: int = 120) -> Path:
    """Draw the map (matplotlib Agg, no display needed).

    The margin [m] is a colour map over the feasible cells; failing cells are
    coloured by category (legend with cell counts); the base gait's point is a
    star and the best margin a circle.

    Args:
        result: the map.
        path: the PNG file to write.
        dpi: resolution [dots per inch].

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    path = Path(path)
    fig = Figure(figsize=(8.0, 6.4), layout='constrained')
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    xe, ye = _edges(result.x_values), _edges(result.y_values)
    margin = np.ma.masked_where(~result.feasible, result.margin)
    if np.any(result.feasible):
        mesh = ax.pcolormesh(xe, ye, margin, cmap='YlGn',
                             vmin=float(np.nanmin(result.margin)),
                             vmax=float(np.nanmax(result.margin)))
        fig.colorbar(mesh, ax=ax, label='double-support stability margin [m]')
    index = np.full(result.shape, -1)
    for k, label in enumerate(FAILURE_LABELS):
        index[result.failure == label] = k
    if np.any(index >= 0):
        colours = ListedColormap([c.colour for c in FAILURE_CATEGORIES])
        norm = BoundaryNorm(np.arange(len(FAILURE_LABELS) + 1) - 0.5, len(FAILURE_LABELS))
        ax.pcolormesh(xe, ye, np.ma.masked_where(index < 0, index), cmap=colours,
                      norm=norm)
    handles: List[Any] = [
        Patch(facecolor=c.colour, edgecolor='0.3', label=f'{c.label} ({n})')
        for c in FAILURE_CATEGORIES for label, n in result.failure_counts().items()
        if c.label == label]
    bx, by = getattr(result.base, result.x_name), getattr(result.base, result.y_name)
    if bx is not None and by is not None:
        inside = xe[0] <= bx <= xe[-1] and ye[0] <= by <= ye[-1]
        handles.append(Line2D([], [], ls='none', marker='*', ms=14, mfc='white',
                              mec='black', label='base gait' + (
                                  '' if inside else ' (outside the map)')))
        if inside:
            ax.plot([bx], [by], ls='none', marker='*', ms=14, mfc='white', mec='black')
    best = result.best()
    if best is not None:
        ax.plot([best[1]], [best[2]], ls='none', marker='o', ms=8, mfc='none',
                mec='red', mew=2)
        handles.append(Line2D([], [], ls='none', marker='o', ms=8, mfc='none',
                              mec='red', mew=2, label=f'best margin {best[0]:.3f} m'))
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    ax.set_xlabel(axis_label(result.x_name))
    ax.set_ylabel(axis_label(result.y_name))
    ny, nx = result.shape
    ax.set_title(f'robot {result.robot}: feasibility and stability margin\n'
                 f'{nx} x {ny} grid, {100 * result.feasible_fraction:.0f} % feasible, '
                 f'{result.elapsed:.1f} s')
    if handles:
        fig.legend(handles=handles, loc='outside lower center', ncol=4, fontsize='small')
    fig.savefig(path, dpi=dpi)
    return path


def axis_label(name: str) -> str:
    """Axis label of parameter ``name``: name, paper symbol (mathtext) and unit."""
    spec = PARAMETER_SPECS[name]
    head, _, tail = spec.symbol.partition('_')
    symbol = {'mu': r'\mu'}.get(head, head) + (f'_{{{tail}}}' if tail else '')
    unit = f' [{spec.unit}]' if spec.unit != '-' else ' [-]'
    return f'{name.replace("_", " ")} ${symbol}${unit}'


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted or unsorted grid values (midpoints; +-5 % for one)."""
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        half = 0.05 * abs(v[0]) or 0.05
        return np.array([v[0] - half, v[0] + half])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])
