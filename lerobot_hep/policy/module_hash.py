"""Identity hashing for escnn's basis-expansion modules: torch's module walks stop costing a fifth of a training step.

torch hashes every submodule each time it walks a model (``parameters()``, ``buffers()``, ``modules()``,
``train()``), and lerobot-train walks the policy several times per step (``policy.train()``, gradient clipping over
``policy.parameters()``). escnn's ``BlocksBasisExpansion`` and ``SingleBlockBasisExpansion`` define ``__hash__`` and
``__eq__`` over their whole kernel basis (scipy rotations, ``allclose`` comparisons): on the CPU preset's model one
``train()`` took about 190 ms and one ``parameters()`` about 90 ms, against a step of about 1 s.

:func:`use_identity_hashing` gives the instances inside a built model identity hashing and equality (object
identity is what torch's walks need). escnn's own caches key these modules by their basis, not by the module, and
are filled at construction; parameters, buffers, the state dict and every value computed are unchanged (tests check).
"""

from __future__ import annotations

from torch import nn

_IDENTITY_HASHED: dict[type, type] = {}


def _identity_hashed(cls: type) -> type:
    if cls not in _IDENTITY_HASHED:
        _IDENTITY_HASHED[cls] = type(cls.__name__, (cls,), {
            "__hash__": object.__hash__,
            "__eq__": object.__eq__,
            "__module__": cls.__module__,
            "__doc__": f"{cls.__name__} with identity hashing (lerobot_hep.policy.module_hash).",
        })
    return _IDENTITY_HASHED[cls]


def use_identity_hashing(model: nn.Module) -> nn.Module:
    """Switch every submodule of ``model`` whose class overrides ``__hash__`` to identity hashing; returns
    ``model``. Idempotent."""
    stack = [model]
    while stack:  # not model.modules(): that walk hashes, and equal-hashing modules would hide each other
        module = stack.pop()
        cls = type(module)
        if cls.__hash__ is not object.__hash__ and cls not in _IDENTITY_HASHED.values():
            module.__class__ = _identity_hashed(cls)
        stack.extend(child for child in module._modules.values() if child is not None)
    return model
