"""A HEP checkpoint keeps escnn's filter bases: loaded where escnn built other bases, it still gives its actions."""

import contextlib
import logging

import torch
from escnn.nn.modules.basismanager import basisexpansion_singleblock

from lerobot_hep.policy.filter_bases import BASIS_BUFFER
from lerobot_hep.policy.modeling_hep import HEPPolicy

from .test_policy import block_scenes, make_config, relative_error, run


@contextlib.contextmanager
def escnn_built_other_bases(seed=0):
    """escnn as on a machine whose cache picked other bases of the same kernel spaces: every basis this process
    shares is mixed by a random orthogonal matrix over its basis elements (still equivariant), restored after."""
    gen = torch.Generator().manual_seed(seed)
    shared = [expansion.sampled_basis for expansion in basisexpansion_singleblock._stored_filters.values()]
    originals = [basis.clone() for basis in shared]
    with torch.no_grad():
        for basis in shared:
            mix, _ = torch.linalg.qr(torch.randn(basis.shape[0], basis.shape[0], generator=gen))
            basis.copy_(torch.einsum("jk,k...->j...", mix, basis))
    try:
        yield
    finally:
        with torch.no_grad():
            for basis, original in zip(shared, originals, strict=True):
                basis.copy_(original)


def test_a_checkpoint_gives_its_actions_where_escnn_built_other_bases(tmp_path, caplog):
    torch.manual_seed(0)
    policy = HEPPolicy(make_config()).eval()
    cloud, states = block_scenes()
    noise = torch.randn(2, policy.config.horizon, 10, generator=torch.Generator().manual_seed(1))
    actions, keypose = run(policy, cloud, states, noise)
    policy.save_pretrained(tmp_path)
    coefficients_only = {k: v for k, v in policy.state_dict().items() if not k.endswith(BASIS_BUFFER)}

    with escnn_built_other_bases():
        torch.manual_seed(0)
        elsewhere = HEPPolicy(make_config()).eval()
        with caplog.at_level(logging.WARNING):
            elsewhere.load_state_dict(coefficients_only)  # a checkpoint of lerobot-hep <= 0.4
        assert "holds no escnn filter bases" in caplog.text
        # what such a checkpoint gave on that machine: other filters, other actions
        elsewhere_actions, _ = run(elsewhere, cloud, states, noise)
        assert relative_error(elsewhere_actions, actions) > 1e-3

        loaded = HEPPolicy.from_pretrained(tmp_path).eval()
        loaded_actions, loaded_keypose = run(loaded, cloud, states, noise)
        assert torch.equal(loaded_actions, actions) and torch.equal(loaded_keypose, keypose)
        # loading wrote the bases into the loaded model's own copies only
        assert torch.equal(run(elsewhere, cloud, states, noise)[0], elsewhere_actions)
    assert torch.equal(run(policy, cloud, states, noise)[0], actions)


def test_a_model_shares_its_bases_between_its_own_layers_only():
    torch.manual_seed(0)
    first, second = HEPPolicy(make_config()), HEPPolicy(make_config())
    bases = [{b.data_ptr() for n, b in p.named_buffers(remove_duplicate=False) if n.endswith(BASIS_BUFFER)}
             for p in (first, second)]
    n_layers = sum(n.endswith(BASIS_BUFFER) for n, _ in first.named_buffers(remove_duplicate=False))
    assert 1 < len(bases[0]) < n_layers  # shared within the model
    assert not bases[0] & bases[1]
    for (name, a), (_, b) in zip(first.state_dict().items(), second.state_dict().items(), strict=True):
        if name.endswith(BASIS_BUFFER):
            assert torch.equal(a, b), name  # the same values, built by the same escnn


def test_migrating_a_0_4_checkpoint_writes_this_machine_s_bases_into_it(tmp_path, capsys):
    """lerobot-hep 0.4 wrote no bases; the migration rewrites model.safetensors with the bases escnn built here (on
    the training machine: those it trained with), which from then on travel with the checkpoint."""
    from safetensors.torch import load_file, save_file

    from lerobot_hep.policy.migrate_checkpoint import main as migrate_main

    torch.manual_seed(0)
    HEPPolicy(make_config()).save_pretrained(tmp_path)
    weights = tmp_path / "model.safetensors"
    saved = load_file(weights)
    assert any(k.endswith(BASIS_BUFFER) for k in saved)
    save_file({k: v for k, v in saved.items() if not k.endswith(BASIS_BUFFER)}, weights)  # as 0.4 wrote it
    migrate_main([str(tmp_path)])
    assert "added this machine's escnn filter bases" in capsys.readouterr().out
    migrated = load_file(weights)
    assert migrated.keys() == saved.keys() and all(torch.equal(migrated[k], v) for k, v in saved.items())
    migrate_main([str(tmp_path)])
    assert capsys.readouterr().out.strip().endswith("up to date")  # idempotent
