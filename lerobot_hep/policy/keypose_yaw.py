"""The keypose's yaw, learned by the high level: an option beyond the paper (``keypose_yaw_symmetry``).

The paper's high level hands the low level a translation; the end effector's rotation at the keypose is left to
the low level, which reads it from its local window and the state history. Where a keyframe's yaw is set by the
scene (the face of a block to push, the sides of a cube to grasp) and the demonstrations turn there once, at the
start of a segment, the low level learns that turn from those few turning frames only. Every frame of a segment
carries its keyframe's yaw, though, and the high level sees the whole scene: so it learns the yaw here, on every
frame, and the low level gets it as one more conditioning pose.

At every voxel the head predicts a planar vector that turns with frequency ``m`` (``m``: the symmetry, e.g. 2 for
a two-finger gripper pushing a face, 4 for grasping a cube; :func:`~.stacked_voxel.planar_vector_reps`): turning the
scene by ``theta`` turns it by ``m theta``. At the keypose voxel its angle ``alpha`` is ``m`` times the yaw, so the
yaw modulo ``2 pi / m`` is ``alpha / m``; it is trained with ``1 - cos(alpha - m psi)`` against the demonstrated
``psi``, a loss that every ``psi + 2 pi k / m`` minimizes alike. At planning the candidate nearest the current yaw
is taken (:func:`nearest_equivalent_yaw`; the simulated experts choose their keyframes' yaw that way).

Why frequency ``m`` and not an ordinary vector at the yaw: a cube turned by a quarter turn is the same cube, so
whatever the network computes from it comes back after a quarter turn, while the yaw to name has moved on by a
quarter turn. ``m`` times the yaw comes back with the cube; an ordinary vector at the yaw cannot (equivariance makes
it vanish on a symmetric object), as a bar's yaw in ``tests/policy/test_keypose_yaw.py`` shows. A push direction
(slide_block) is a full-circle quantity, where either works. On stack_blocks' cubes both heads have stayed at chance
on C4 networks, where a frequency-4 vector does not turn at all; trained alone on C8, the high level learns the
cubes' yaw (benchmarks/results/diagnose/README.md; ``HEPConfig`` warns where ``group_order`` divides ``m``).

Symmetry: turning the scene by ``theta`` about z turns the vectors by ``m theta`` and moves them with the grid,
adds ``theta`` to the current yaw and so to the chosen candidate: the planned yaw is SO(2)-equivariant (exactly for
the quarter turns of the voxel grid) and translation-invariant.
"""

from __future__ import annotations

import math

import torch
from escnn import nn as enn
from torch import Tensor, nn

from .geometry import PoseLayout, pose10_yaw, wrap_angle
from .stacked_voxel import planar_vector_reps
from .unet3d import equivariant_conv3d
from .voxelize import escnn_grid_to_xyz


class KeyposeYawHead(nn.Module):
    """U-Net features -> one planar vector of frequency ``symmetry`` per voxel, ``(B, G, G, G, 2)`` indexed
    ``[b, ix, iy, iz, (v_x, v_y)]``: its angle is ``symmetry`` times the keypose yaw there (module doc).

    A 1x1x1 equivariant convolution from the regular fields of ``in_type`` to that field type; He initialised (not
    zero: the angle of a zero vector is undefined). The ``frequency`` buffer marks checkpoints of this head: one
    without it comes from lerobot-hep 0.3 or earlier, whose head read the yaw itself off an ordinary vector.
    """

    def __init__(self, in_type: enn.FieldType, symmetry: int) -> None:
        super().__init__()
        gspace = in_type.gspace
        reps = planar_vector_reps(gspace.fibergroup, symmetry)
        self.conv = equivariant_conv3d(in_type, enn.FieldType(gspace, reps), 1)
        self.register_buffer("frequency", torch.tensor(symmetry))
        self.register_load_state_dict_pre_hook(_refuse_ordinary_vector_heads)

    def forward(self, features: enn.GeometricTensor) -> Tensor:
        vectors = self.conv(features).tensor  # (B, 2, -Z, -Y, X): escnn order
        return torch.stack([escnn_grid_to_xyz(vectors[:, i]) for i in range(2)], dim=-1)


def _refuse_ordinary_vector_heads(module, state_dict, prefix, *_) -> None:
    if any(k.startswith(prefix) for k in state_dict) and f"{prefix}frequency" not in state_dict:
        raise ValueError(
            "this HEP checkpoint's keypose yaw head was written by lerobot-hep 0.3 or earlier, whose head read the yaw "
            "off an ordinary vector; since 0.4 it predicts m times the yaw (a frequency-m vector, "
            "lerobot_hep/policy/keypose_yaw.py), so its weights mean something else: retrain it, or load it in an "
            "environment with lerobot_policy_hep==0.3.0")


def vectors_at(vectors: Tensor, index: Tensor) -> Tensor:
    """``(B, G, G, G, 2)`` vector grid, ``(B, 3)`` long voxel indices -> the ``(B, 2)`` vectors there."""
    b = torch.arange(vectors.shape[0], device=vectors.device)
    return vectors[b, index[:, 0], index[:, 1], index[:, 2]]


def yaw_alignment(vectors: Tensor, yaw: Tensor, symmetry: int) -> Tensor:
    """``cos(alpha - m psi)`` ``(B,)`` of ``(B, 2)`` vectors at angle ``alpha`` against yaws ``psi`` ``(B,)``: 1 where
    ``alpha / m`` is one of the yaws equivalent to ``psi`` modulo ``2 pi / m``, smooth in the vector (0 at a zero
    vector)."""
    x, y = vectors[..., 0].float(), vectors[..., 1].float()
    target = torch.polar(torch.ones_like(yaw, dtype=torch.float32), -symmetry * yaw.float())
    # |v| from the components: the gradient of abs() at a zero vector is NaN
    return (torch.complex(x, y) * target).real / (x * x + y * y + 1e-12).sqrt()


def keypose_yaw_loss(vectors: Tensor, yaw: Tensor, symmetry: int) -> tuple[Tensor, Tensor]:
    """The loss ``mean(1 - cos(alpha - m psi))`` and the ``(B,)`` angle errors ``|alpha / m - psi|`` modulo
    ``2 pi / m`` (radians, for logging)."""
    loss = (1 - yaw_alignment(vectors, yaw, symmetry)).mean()
    with torch.no_grad():
        errors = wrap_angle(vector_yaw(vectors, symmetry) - yaw, 2 * math.pi / symmetry).abs()
    return loss, errors


def vector_yaw(vectors: Tensor, symmetry: int) -> Tensor:
    """``(..., 2)`` vectors of frequency ``m`` -> ``(...)`` one of the yaws they name, ``atan2(v_y, v_x) / m``
    (radians; the others differ by multiples of ``2 pi / m``)."""
    return torch.atan2(vectors[..., 1], vectors[..., 0]) / symmetry


def nearest_equivalent_yaw(yaw: Tensor, reference: Tensor, symmetry: int) -> Tensor:
    """The yaw equivalent to ``yaw`` modulo ``2 pi / symmetry`` nearest ``reference`` (both ``(B,)`` radians)."""
    return reference + wrap_angle(yaw - reference, 2 * math.pi / symmetry)


def keypose_pose(state: Tensor, keypose: Tensor, yaw: Tensor, layout: PoseLayout) -> Tensor:
    """``(B, D)`` the current state moved to ``keypose`` ``(B, 3)`` and turned about z to ``yaw`` ``(B,)``: the pose
    row that tells the low level where the keypose is and how the end effector should be turned there (the gripper
    entry stays the current one)."""
    turned = layout.rotate_z(state, yaw - pose10_yaw(state))
    turned[..., :3] = keypose
    return turned
