"""Read-only numpy arrays: the one helper every immutable result of biped_gait uses.

Frozen dataclasses, robot constants and sampled gaits hand out numpy arrays that
must not change behind their owner's back; :func:`readonly` makes them so.
"""

from typing import Any, Optional

import numpy as np


def readonly(values: Any, dtype: Optional[Any] = None, copy: bool = True) -> np.ndarray:
    """``values`` as a read-only numpy array (``array.flags.writeable`` False).

    Args:
        values: anything :func:`numpy.array` accepts.
        dtype: the element type (None: as numpy infers it, or the array's own).
        copy: True: always a new array, so the caller's ``values`` stay writable.
            False: ``values`` itself when it already is a C-contiguous array of
            that dtype (then the caller hands it over and must keep no writable
            reference), else a contiguous copy.

    Returns:
        The read-only array (at least one dimension when ``copy`` is False).
    """
    array = np.array(values, dtype=dtype) if copy else np.ascontiguousarray(values, dtype=dtype)
    array.setflags(write=False)
    return array
