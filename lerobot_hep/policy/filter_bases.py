"""escnn's sampled filter bases: each model owns its copies, and its checkpoints carry them.

An escnn layer's filter is its learned coefficients times a sampled basis of the equivariant kernels
(``SingleBlockBasisExpansion.sampled_basis``, shape ``(basis, out, in, points)``). escnn builds that basis when the
layer is made, and which basis of the kernel space it picks rests on numerical decompositions (restricted irreps,
Clebsch-Gordan tensors) that escnn caches on disk under its package (``escnn/group/_cache``): a machine that
computes them afresh can pick another basis of the same space. The same coefficients then make other filters, so a
checkpoint of coefficients alone is only the policy it was on machines whose cache matches the writer's (measured:
loaded beside an emptied cache, the high level's outputs moved by up to 0.67 on a scale of 8.8). A checkpoint
therefore keeps the bases too (about 54,000 numbers for the CPU preset), and loading writes them into the model.

escnn shares one basis module between all layers of a process that sample the same basis; loading a checkpoint's
bases into those shared modules would change every other model in the process. :func:`own_filter_bases` gives a
model its own copies first (shared between its own layers as before).
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Iterable

from escnn.nn.modules.basismanager.basisexpansion_singleblock import SingleBlockBasisExpansion
from torch import nn

BASIS_BUFFER = "sampled_basis"


def own_filter_bases(model: nn.Module) -> nn.Module:
    """Replace each escnn basis module in ``model`` by a copy only ``model`` holds (one copy per shared module, so
    the model's own layers keep sharing); returns ``model``. The values, and so every output, are unchanged."""
    copies: dict[int, SingleBlockBasisExpansion] = {}
    for module in list(model.modules()):
        for name, child in module._modules.items():
            if isinstance(child, SingleBlockBasisExpansion):
                if id(child) not in copies:
                    # the analytic basis is kept by reference (escnn's groups cannot be copied); the sampled one is
                    # made contiguous, as safetensors stores no views (escnn's is a permuted one)
                    own = copy.deepcopy(child, memo={id(child.basis): child.basis})
                    own.sampled_basis = own.sampled_basis.contiguous()
                    copies[id(child)] = own
                module._modules[name] = copies[id(child)]
    return model


def holds_filter_bases(keys: Iterable[str], prefix: str = "") -> bool:
    """Whether checkpoint keys (those under ``prefix``) include escnn's bases: False for lerobot-hep 0.4 or earlier."""
    return any(key.startswith(prefix) and key.endswith(BASIS_BUFFER) for key in keys)


def keep_own_bases_if_the_checkpoint_has_none(module: nn.Module, state_dict: dict, prefix: str, *_) -> None:
    """Load-state-dict pre-hook: a checkpoint from lerobot-hep 0.4 or earlier holds no bases; keep the model's own
    (this machine's escnn's) and say so, since its actions equal its writer's only where escnn built the same ones."""
    if holds_filter_bases(state_dict, prefix):
        return
    own = {prefix + name: basis for name, basis in module.named_buffers(remove_duplicate=False)
           if name.endswith(BASIS_BUFFER)}
    if not own:
        return
    logging.getLogger(__name__).warning(
        "this HEP checkpoint holds no escnn filter bases (written by lerobot-hep 0.4 or earlier): using the ones escnn "
        "built here, which give the writer's actions only if this machine's escnn cache picked the same bases; on the "
        "machine that trained it, python -m lerobot_hep.policy.migrate_checkpoint <pretrained_model> writes them in"
    )
    state_dict.update(own)
