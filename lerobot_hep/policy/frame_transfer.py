"""Frame Transfer (paper section 4.1): re-express observations and actions relative to the keypose.

``tau(o, t) = o - t`` and ``tau(a, t) = a - t`` act on the xyz part only (point positions, the translation of a pose);
orientation, gripper and colour are untouched. ``tau`` commutes with rotations about z applied to both arguments
(``tau(g o, g t) = g tau(o, t)``) and is invariant to a common translation (``tau(o + s, t + s) = tau(o, t)``), which is
what makes the hierarchical policy T(3) x SO(2) equivariant (paper propositions 4.2-4.3).
"""

from __future__ import annotations

from torch import Tensor


def _translate(x: Tensor, offset: Tensor) -> Tensor:
    """Add ``offset`` ``(B, 3)`` to the xyz channels of ``x`` ``(B, ..., C>=3)``."""
    out = x.clone()
    out[..., :3] += offset.reshape((offset.shape[0],) + (1,) * (x.dim() - 2) + (3,))
    return out


def frame_transfer(x: Tensor, origin: Tensor) -> Tensor:
    """Move points or poses ``(B, ..., C>=3)`` into the frame whose origin is ``origin`` ``(B, 3)``.

    The first three channels are positions in metres; any further channels are left alone.
    """
    return _translate(x, -origin)


def inverse_frame_transfer(x: Tensor, origin: Tensor) -> Tensor:
    """Exact inverse of :func:`frame_transfer`: ``inverse_frame_transfer(frame_transfer(x, t), t) == x``."""
    return _translate(x, origin)
