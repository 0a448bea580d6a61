"""Mixed precision (--precision bf16) and devices (--device): what runs in bfloat16 and what stays
fp32, how close a bf16 step is to the fp32 one, and checkpoints that move between configurations."""
import copy
import dataclasses
import json
import os

import numpy as np
import pytest
import torch

import cli
import envs
import runlog
import oe

DIMS = {"o": 25, "g": 3, "u": 4, "T": 50}


def batch(n=256, n_demo=64, seed=0):
    rng = np.random.default_rng(seed)
    return {"o": rng.normal(size=(n, 25)).astype(np.float32), "g": rng.normal(size=(n, 3)).astype(np.float32),
            "o2": rng.normal(size=(n, 25)).astype(np.float32), "u": rng.uniform(-1, 1, (n, 4)).astype(np.float32),
            "r": -rng.integers(0, 2, n).astype(np.float32), "is_demo": np.arange(n) >= n - n_demo}


def agents(b, **kw):
    """An fp32 agent and a bf16 copy with the very same weights and normaliser."""
    cfg = oe.Config(env="FetchPickAndPlace", demos="given.npz", batch_size=len(b["o"]), demo_rows=int(b["is_demo"].sum()),
                    precision="fp32", **kw).resolved()
    torch.manual_seed(0)
    a32 = oe.Agent(cfg, DIMS, envs.SPARSE_MIN_REWARD)
    a32.update_normalizer(b)
    a16 = copy.deepcopy(a32)
    a16.cfg = dataclasses.replace(cfg, precision="bf16")
    a16.refresh_acting_weights()
    return a32, a16


def test_under_bf16_the_hidden_layers_run_in_bf16_and_the_outputs_targets_and_losses_in_fp32(monkeypatch):
    b = batch()
    _, a16 = agents(b)
    seen = {}
    for name in ("critic_target", "critic_loss", "bc_loss", "actor_loss"):
        real = getattr(oe, name)

        def spy(*args, _real=real, _name=name):
            out = _real(*args)
            seen[_name] = [t.dtype for t in args if isinstance(t, torch.Tensor) and t.is_floating_point()] + [out.dtype]
            return out
        monkeypatch.setattr(oe, name, spy)
    layer_dtypes = {}
    for net in ("actor", "critic"):
        for i, m in enumerate(getattr(a16, net).net):
            if isinstance(m, torch.nn.Linear):
                m.register_forward_hook(lambda mod, inp, out, key=f"{net}.{i}": layer_dtypes.update({key: out.dtype}))
    a16.update(b)
    for name, dtypes in seen.items():          # Q, Q', y, pi, a, and every loss
        assert set(dtypes) == {torch.float32}, name
    hidden = {k: v for k, v in layer_dtypes.items() if not k.endswith(".6")}
    assert set(hidden.values()) == {torch.bfloat16}
    assert layer_dtypes["critic.6"] == layer_dtypes["actor.6"] == torch.float32
    for net in ("actor", "critic", "actor_targ", "critic_targ"):     # master weights and Adam state
        assert all(p.dtype == torch.float32 for p in getattr(a16, net).parameters())
    for opt in (a16.actor_opt, a16.critic_opt):
        assert all(s["exp_avg"].dtype == torch.float32 for s in opt.state.values())


def test_a_bf16_step_moves_every_parameter_close_to_where_the_fp32_step_moves_it():
    """Tolerances: bf16 keeps 8 bits of mantissa (a relative rounding of 2^-8 = 0.4% per value). The
    critic's gradient passes through its own bf16 layers only: measured within 3.5% per tensor over 6
    batches, we allow 6%. The actor's passes through the critic's backward (dQ/da, small values from
    cancellations at a fresh critic) and then its own: measured within 18%, we allow 25%. Adam's first
    step moves each element by lr * g/|g|, so an element whose gradient is near zero may move the other
    way: every element lies within 2 lr of the fp32 step's result, and the two steps point the same
    way (cosine > 0.85; measured 0.89 or more)."""
    b = batch(n=1024, n_demo=128)
    a32, a16 = agents(b)
    before = {k: {n: p.detach().clone() for n, p in getattr(a32, k).named_parameters()} for k in ("actor", "critic")}
    a32.update(b)
    a16.update(b)
    for k in ("actor", "critic"):
        p32, p16 = dict(getattr(a32, k).named_parameters()), dict(getattr(a16, k).named_parameters())
        lr = a32.cfg.lr_actor if k == "actor" else a32.cfg.lr_critic
        for name, p in p32.items():
            g_err = (p16[name].grad - p.grad).norm() / p.grad.norm()
            assert g_err < (0.25 if k == "actor" else 0.06), f"{k}.{name}: gradient differs by {g_err:.3f}"
            d32, d16 = p.detach() - before[k][name], p16[name].detach() - before[k][name]
            assert (d16 - d32).abs().max() <= 2 * lr * 1.001, f"{k}.{name}"
            cos = torch.nn.functional.cosine_similarity(d16.flatten(), d32.flatten(), 0)
            assert cos > 0.85, f"{k}.{name}: steps at cosine {cos:.3f}"


def test_fp32_is_the_default_and_auto_picks_bf16_only_where_the_cpu_multiplies_bf16_natively(monkeypatch):
    assert oe.Config().precision == "fp32" and not oe.Config().bf16
    assert oe.Config(precision="bf16").bf16
    for native in (True, False):
        monkeypatch.setattr(oe, "native_bf16_matmuls", lambda: native)
        assert oe.Config(precision="auto").bf16 == native


@pytest.mark.parametrize("flags, message", [
    (["--precision", "fp16"], "--precision must be fp32, bf16 or auto"),
    (["--device", "tpu"], "--device must be cpu, cuda or auto"),
])
def test_an_unknown_precision_or_device_is_refused_in_one_line(flags, message, capsys):
    assert cli.cli(argv=["--env", "BitFlip", *flags]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_cuda_without_a_gpu_is_refused_in_one_line(capsys):
    assert cli.cli(argv=["--env", "BitFlip", "--device", "cuda"]) == 2
    assert "no CUDA device" in capsys.readouterr().err


TINY = ["--env", "BitFlip", "--no-discrete-bitflip", "--n-bits", "4", "--cycles", "2", "--optim-steps", "3",
        "--hidden", "16", "--layers", "1", "--test-episodes", "4", "--no-progress", "--her-strategy", "future"]


def test_an_explicit_device_holds_networks_optimiser_state_and_normaliser_there(tmp_path):
    cfg = oe.Config(env="BitFlip", n_bits=4, cycles=2, optim_steps=3, hidden=16, layers=1, test_episodes=4,
                    progress=False, epochs=1, her_strategy="future", device="cpu", run_dir=str(tmp_path / "r"))
    run = oe.train(cfg)
    agent = run.agent
    assert agent.device == torch.device("cpu")
    for net in agent.NETWORKS:
        assert all(p.device == agent.device for p in getattr(agent, net).parameters())
    for opt in agent.OPTIMISERS:
        assert all(s["exp_avg"].device == agent.device for s in getattr(agent, opt).state.values())
    assert agent.o_norm._mean_t.device == agent.device


def test_a_checkpoint_saved_by_one_configuration_loads_into_another(tmp_path, capsys):
    """Saved in bf16 on one device, played and resumed under another: the weights are the same numbers."""
    d = str(tmp_path / "run")
    cli.main(TINY + ["--epochs", "1", "--precision", "bf16", "--device", "cpu", "--run-dir", d])
    saved = runlog.load_checkpoint(d)
    assert saved["config"]["precision"] == "bf16"
    assert cli.main(["--resume", d, "--epochs", "2", "--device", "auto"]) == 0
    assert runlog.load_checkpoint(d)["epoch"] == 2
    assert cli.main(["--play", d, "--device", "cpu"]) == 0
    assert "test success" in capsys.readouterr().out
    cfg = dataclasses.replace(oe.Config(**saved["config"]), precision="fp32", device="auto", demos="none")
    run = oe.Run(cfg)
    run.agent.load_state_dict(saved["agent"])
    for k, v in saved["agent"]["actor"].items():
        assert torch.equal(run.agent.actor.state_dict()[k].cpu(), v)


def test_auto_precision_is_decided_when_a_run_starts_and_a_resume_on_another_cpu_keeps_it(tmp_path, monkeypatch):
    """A run's arithmetic never changes under it: its checkpoint and config.json say which precision 'auto' chose."""
    d = str(tmp_path / "run")
    monkeypatch.setattr(oe, "native_bf16_matmuls", lambda: True)
    assert cli.main(TINY + ["--epochs", "1", "--precision", "auto", "--run-dir", d]) == 0
    saved = runlog.load_checkpoint(d)
    with open(os.path.join(d, "config.json")) as f:
        assert saved["config"]["precision"] == json.load(f)["precision"] == "bf16"
    monkeypatch.setattr(oe, "native_bf16_matmuls", lambda: False)     # the machine it resumes on has none
    assert oe.Config(precision="auto").resolved().precision == "fp32"
    run = oe.train(dataclasses.replace(oe.Config(**saved["config"]), epochs=2), resume=saved)
    assert run.cfg.bf16 and run.epoch == 2
