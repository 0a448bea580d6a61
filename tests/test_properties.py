"""Properties of the sampler, the buffers and the normaliser, checked by hypothesis on many shapes.

Every example draws its own episode counts, horizons, batch sizes and seeds; each property runs
PROPERTY_EXAMPLES examples in CI (derandomized, so a failure reproduces)."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import oe

PROPERTY_EXAMPLES = 60
prop = settings(max_examples=PROPERTY_EXAMPLES, deadline=None, derandomize=True)


def labelled_episodes(E, T, g_dim=3):
    """Episodes whose every entry says where it came from: o[e, t] = (e, t); ag[e, t] = (e, t, 1);
    the original goals g[e, t] = (e, t, -1) are never an achieved goal."""
    e, t = np.meshgrid(np.arange(E), np.arange(T + 1), indexing="ij")
    pad = np.zeros((E, T + 1, g_dim - 3))
    ag = np.concatenate([np.stack([e, t, np.ones_like(e)], -1), pad], -1).astype(np.float32)
    g = ag[:, :T].copy()
    g[..., 2] = -1
    return {"o": np.stack([e, t], -1).astype(np.float32), "ag": ag, "g": g,
            "u": np.zeros((E, T, 2), np.float32)}


def reward_fn(ag, g):
    """A goal env's compute_reward: 0 where the goals match, else -1."""
    return -(np.abs(ag - g).sum(-1) > 0).astype(np.float32)


@prop
@given(E=st.integers(1, 6), T=st.integers(1, 12), n=st.integers(1, 300), k=st.integers(0, 8),
       strategy=st.sampled_from(["final", "future", "none"]), seed=st.integers(0, 2**32 - 1))
def test_a_relabelled_goal_is_an_achieved_goal_of_the_same_episode_at_the_strategys_time(E, T, n, k, strategy, seed):
    data = labelled_episodes(E, T)
    batch = oe.sample_her_transitions(data, E, n, strategy, k, reward_fn, np.random.default_rng(seed))
    e, t = batch["o"][:, 0].astype(int), batch["o"][:, 1].astype(int)
    relabelled = batch["g"][:, 2] == 1
    kept = ~relabelled
    # rows not relabelled are the transition's own, unchanged
    np.testing.assert_array_equal(batch["g"][kept], data["g"][e[kept], t[kept]])
    np.testing.assert_array_equal(batch["o2"], data["o"][e, t + 1])
    if strategy == "none" or k == 0:
        assert not relabelled.any()
    ge, gt = batch["g"][relabelled, 0].astype(int), batch["g"][relabelled, 1].astype(int)
    assert (ge == e[relabelled]).all()                               # the same episode
    if strategy == "final":
        assert (gt == T).all()
    if strategy == "future":
        assert ((gt >= t[relabelled] + 1) & (gt <= T)).all()
    # the reward is the env's for the goal now in the row, with the state after the step
    np.testing.assert_array_equal(batch["r"], reward_fn(data["ag"][e, t + 1], batch["g"]))


@settings(max_examples=20, deadline=None, derandomize=True)
@given(k=st.integers(1, 8), strategy=st.sampled_from(["final", "future"]), seed=st.integers(0, 2**32 - 1))
def test_the_relabelled_fraction_is_k_over_k_plus_1_within_sampling_error(k, strategy, seed):
    n = 20_000
    batch = oe.sample_her_transitions(labelled_episodes(4, 10), 4, n, strategy, k, reward_fn,
                                      np.random.default_rng(seed))
    p = k / (k + 1)
    assert abs((batch["g"][:, 2] == 1).mean() - p) <= 4 * np.sqrt(p * (1 - p) / n)


@prop
@given(max_episodes=st.integers(1, 8), stores=st.lists(st.integers(1, 5), min_size=1, max_size=8))
def test_the_episode_buffer_replaces_its_oldest_episodes_first(max_episodes, stores):
    dims = {"o": 2, "g": 3, "u": 2, "T": 3}
    buf = oe.EpisodeBuffer(max_episodes, dims)
    stored = []
    for n in stores:
        eps = labelled_episodes(n, dims["T"])
        ids = len(stored) + np.arange(n)
        eps["o"][..., 0] = ids[:, None]                  # episode number over the whole history
        buf.store(eps)
        stored.extend(ids)
    newest = stored[-max_episodes:]
    assert buf.size == len(newest)
    assert sorted(buf.data["o"][:buf.size, 0, 0].astype(int)) == sorted(newest)


@prop
@given(n=st.integers(2, 512), n_demo=st.integers(1, 128), seed=st.integers(0, 2**32 - 1))
def test_a_mixed_minibatch_has_exactly_n_d_demo_rows_last(n, n_demo, seed):
    n_demo = min(n_demo, n - 1)
    cfg = oe.Config(env="FetchPickAndPlace", demos="given.npz", batch_size=n, demo_rows=n_demo).resolved()
    agent_data, demo_data = labelled_episodes(3, 5), labelled_episodes(2, 5)
    demo_data["o"][..., 0] += 100                          # demo rows are told apart by their o
    buf, demo_buf = oe.EpisodeBuffer(3, {"o": 2, "g": 3, "u": 2, "T": 5}), oe.EpisodeBuffer(2, {"o": 2, "g": 3, "u": 2, "T": 5})
    buf.store(agent_data)
    demo_buf.store(demo_data)
    batch = oe.sample_minibatch(cfg, buf, demo_buf, reward_fn, np.random.default_rng(seed))
    from_demos = batch["o"][:, 0] >= 100
    assert len(batch["is_demo"]) == n and batch["is_demo"].sum() == n_demo
    np.testing.assert_array_equal(batch["is_demo"], from_demos)
    assert from_demos[n - n_demo:].all()                    # the last N_D rows, where Agent.update looks


@prop
@given(batches=st.lists(st.integers(1, 40), min_size=1, max_size=6), size=st.integers(1, 5),
       scale=st.floats(1e-3, 1e3), seed=st.integers(0, 2**32 - 1))
def test_the_normaliser_equals_numpys_mean_and_std_over_everything_it_saw(batches, size, scale, seed):
    rng = np.random.default_rng(seed)
    norm = oe.Normalizer(size, eps=0.01, clip=5.0)
    seen = [rng.normal(3.0, scale, (n, size)) for n in batches]
    for x in seen:
        norm.update(x)
    everything = np.concatenate(seen)
    np.testing.assert_allclose(norm.mean, everything.mean(0), rtol=1e-5, atol=1e-5 * scale)
    np.testing.assert_allclose(norm.std, np.maximum(everything.std(0), 0.01), rtol=1e-3, atol=1e-4 * scale)


@prop
@given(worker_batches=st.lists(st.lists(st.integers(1, 30), min_size=1, max_size=4), min_size=2, max_size=4),
       seed=st.integers(0, 2**32 - 1))
def test_the_normaliser_of_every_worker_holds_the_statistics_of_all_workers_data(worker_batches, seed):
    """Workers update in lockstep; allreduce_sum adds what each saw (simulated here in one process)."""
    rng = np.random.default_rng(seed)
    steps = min(len(b) for b in worker_batches)
    data = [[rng.normal(size=(n, 2)) for n in b[:steps]] for b in worker_batches]
    norms = [oe.Normalizer(2, eps=0.01, clip=5.0) for _ in data]
    for step in range(steps):
        batches = [d[step] for d in data]
        total = sum(np.concatenate([x.sum(0), np.square(x).sum(0), [len(x)]]) for x in batches)
        with pytest.MonkeyPatch.context() as m:
            m.setattr(oe, "allreduce_sum", lambda local: total)
            for norm, x in zip(norms, batches):
                norm.update(x)
    everything = np.concatenate([x for d in data for x in d])
    for norm in norms:
        np.testing.assert_allclose(norm.mean, everything.mean(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(norm.std, np.maximum(everything.std(0), 0.01), rtol=1e-4)
        assert norm.count == len(everything)
