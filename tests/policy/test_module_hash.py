"""Identity hashing of escnn's basis-expansion modules changes nothing but the cost of torch's module walks."""

import torch
from escnn import gspaces
from escnn import nn as enn

from lerobot_hep.policy.module_hash import use_identity_hashing


def build():
    torch.manual_seed(0)
    gspace = gspaces.rot2dOnR3(4)
    a = enn.FieldType(gspace, 2 * [gspace.regular_repr])
    b = enn.FieldType(gspace, 3 * [gspace.regular_repr])
    # two convolutions with identical bases: escnn's __eq__ calls their basis modules equal
    return enn.SequentialModule(enn.R3Conv(a, b, 3, padding=1), enn.ReLU(b), enn.R3Conv(b, b, 3, padding=1),
                                enn.R3Conv(b, b, 3, padding=1)), a


def test_identity_hashing_keeps_state_and_outputs():
    plain, in_type = build()
    fast, _ = build()
    use_identity_hashing(fast)
    assert use_identity_hashing(fast) is fast  # idempotent
    assert list(plain.state_dict()) == list(fast.state_dict())
    for (k, v), w in zip(plain.state_dict().items(), fast.state_dict().values(), strict=True):
        assert torch.equal(v, w), k
    assert [n for n, _ in plain.named_parameters()] == [n for n, _ in fast.named_parameters()]
    x = enn.GeometricTensor(torch.randn(2, in_type.size, 5, 5, 5), in_type)
    assert torch.equal(plain(x).tensor, fast(x).tensor)
    plain.eval(), fast.eval()
    assert torch.equal(plain(x).tensor, fast(x).tensor)


def test_every_basis_module_hashes_by_identity():
    model, _ = build()
    expansions = [m for m in model.modules() if "BasisExpansion" in type(m).__name__]
    assert expansions and any(type(m).__hash__ is not object.__hash__ for m in expansions)
    use_identity_hashing(model)
    walked = list(model.modules())
    expansions = [m for m in walked if "BasisExpansion" in type(m).__name__]
    assert all(type(m).__hash__ is object.__hash__ for m in expansions)
    assert len({id(m) for m in walked}) == len(walked)  # no module hides another any more
    assert all(isinstance(m, torch.nn.Module) for m in expansions)
