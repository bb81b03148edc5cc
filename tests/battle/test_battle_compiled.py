"""The compiled engine equals the numpy reference engine bit for bit, step after step."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import critique
import critique.battle as cb
from critique.battle import _kernels, engine, policies
from critique.battle.state import CYCLE_LIMIT, NEVER, SIDE, SWING
from critique.jit import drop_stale_cache, kernel_sources
from critique.policy import log_probs
from tests.battle import engine_reference

POLICIES = {"builtin": cb.builtin, "focus_fire": cb.focus_fire,
            "focus_fire_naive": cb.focus_fire_naive,
            "random": cb.log_linear(np.zeros(27)),  # friendly fire: friends are legal targets
            "log_linear": cb.log_linear(np.random.default_rng(3).normal(size=27) + 0.5)}
CUSTOM = cb.load_map({"width": 9, "height": 7, "friends": [[0, 0], [0, 6], [4, 3]],
                      "enemies": [[8, 0], [8, 6]]})


def assert_same_state(got, want, where):
    for name in want._arrays():
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name),
                                      err_msg=f"{where}: {name}")


def play_both(maps, seeds, policy, *, cycle_limit=CYCLE_LIMIT, kill_bonus=50.0,
              illegal=0.1):
    """Play the same battles on both engines; compare every array after every step.

    Returns:
        The compiled engine's final state, each step's outcome, and per step the
        number of friends hurt by the swing of a friend.
    """
    compiled = engine.start(maps, [np.random.default_rng(x) for x in seeds],
                            cycle_limit=cycle_limit)
    reference = compiled.copy()
    rng = np.random.default_rng(list(seeds))
    outcomes, friendly_hits = [], []
    for t in range(cycle_limit // 20 + 1):
        # friends in a swing at a friend, and that friend's hp, before the step
        b, u = np.nonzero((compiled.mode[:, :SIDE] == SWING) & compiled.alive[:, :SIDE]
                          & (compiled.swing_target[:, :SIDE] >= 0)
                          & (compiled.swing_target[:, :SIDE] < SIDE))
        victims = compiled.swing_target[b, u]
        hp_before = compiled.hp[b, victims].copy()
        X, mask = cb.features(compiled)
        actions, _ = policy(compiled, X, mask, rng.random((compiled.batch, 5)))
        noise = rng.random(actions.shape) < illegal
        actions[noise] = rng.integers(-3, 13, noise.sum())  # illegal orders, out of range too
        got = engine.step(compiled, actions, kill_bonus=kill_bonus)
        want = engine_reference.step(reference, actions, kill_bonus=kill_bonus)
        assert_same_state(compiled, reference, f"step {t}")
        for field in ("reward", "terminated", "truncated"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field),
                                          err_msg=f"step {t}: {field}")
        friendly_hits.append(int((compiled.hp[b, victims] < hp_before).sum()))
        outcomes.append(got)
        if compiled.done.all():
            break
    assert compiled.done.all()
    return compiled, outcomes, friendly_hits


@pytest.mark.parametrize("policy", sorted(POLICIES))
@pytest.mark.parametrize("map_name", ["map1", "map2", "random", "custom"])
def test_compiled_engine_equals_numpy_reference(map_name, policy):
    seeds = range(12)
    maps = {"random": [cb.random_map(np.random.default_rng(s)) for s in seeds],
            "custom": CUSTOM}.get(map_name) or cb.get_map(map_name)
    state, _, _ = play_both(maps, seeds, POLICIES[policy])
    assert (~state.alive).any(), "the battles must see deaths"


def test_compiled_engine_equals_reference_through_timeouts_and_friendly_fire():
    # A short cycle limit cuts most battles; the uniform policy attacks friends too.
    state, outcomes, friendly_hits = play_both(cb.MAP1, range(16), POLICIES["random"],
                                               cycle_limit=400, kill_bonus=7.5)
    truncated = np.any([o.truncated for o in outcomes], axis=0)
    assert truncated.any() and (state.ready[truncated] == NEVER).all()
    # friends swung at friends and hurt them, in the compared battles
    assert sum(friendly_hits) > 0


def test_units_that_never_meet_time_out_alike():
    far = cb.load_map({"width": 30, "height": 3, "friends": [[0, 0]], "enemies": [[29, 2]]})
    def no_orders(s, X, m, u):
        return np.full((s.batch, 5), -1), np.zeros((s.batch, 5))

    state, outcomes, _ = play_both(far, range(3), no_orders, cycle_limit=200, illegal=0.0)
    assert outcomes[-1].truncated.all() and state.cycle.tolist() == [200] * 3


def test_advance_equals_reference_for_any_number_of_cycles():
    compiled = engine.start(cb.MAP2, [np.random.default_rng(x) for x in range(8)])
    reference = compiled.copy()
    rng = np.random.default_rng(1)
    for _ in range(60):
        actions = rng.integers(-1, 10, (8, 5))
        engine.order(compiled, actions)
        engine_reference.order(reference, actions)
        cycles = int(rng.integers(0, 45))
        engine.advance(compiled, cycles)
        engine_reference.advance(reference, cycles)
        assert_same_state(compiled, reference, f"advance {cycles}")


def test_parallel_loop_equals_serial_loop():
    a = engine.start(cb.MAP1, [np.random.default_rng(x) for x in range(130)])
    b = a.copy()
    rng = np.random.default_rng(2)
    for _ in range(120):
        actions = rng.integers(-1, 10, (a.batch, 5))
        outs = []
        for kernel, s in ((_kernels.step_all, a), (_kernels.step_all_parallel, b)):
            out = (np.empty(s.batch), np.empty(s.batch, bool), np.empty(s.batch, bool))
            kernel(s.pos, s.hp, s.alive, s.target, s.mode, s.ready, s.hit_at, s.swing_target,
                   s.cycle, s.done, s.grid, s.damage, s.hits, s.width + 2, actions, 20,
                   s.cycle_limit, 50.0, *out, np.zeros((s.batch, 3), np.int64))
            outs.append(out)
        assert_same_state(a, b, "parallel")
        for x, y in zip(*outs, strict=True):
            np.testing.assert_array_equal(x, y)
        if a.done.all():
            break


def test_engine_reads_non_contiguous_state_arrays():
    s = engine.start(cb.MAP1, [np.random.default_rng(x) for x in range(3)])
    ref = s.copy()
    s.hp = np.asfortranarray(s.hp)  # a user's own arrays need not be C-contiguous
    s.pos = np.asfortranarray(s.pos)
    assert not (s.hp.flags.c_contiguous or s.pos.flags.c_contiguous)
    for _ in range(30):
        engine.step(s, np.full((3, 5), 7))
        engine_reference.step(ref, np.full((3, 5), 7))
    assert_same_state(s, ref, "non-contiguous")


@pytest.mark.parametrize("call", [engine.order, engine.step])
@pytest.mark.parametrize("bad", [np.zeros((2, 5)), np.zeros((2, 4), dtype=int),
                                 np.zeros((1, 5), dtype=int), np.zeros(5, dtype=int)])
def test_orders_of_the_wrong_shape_or_type_are_rejected(call, bad):
    s = engine.start(cb.MAP1, [np.random.default_rng(x) for x in range(2)])
    before = s.copy()
    with pytest.raises(ValueError, match=r"actions must be \(2, 5\) integers"):
        call(s, bad)
    assert_same_state(s, before, "rejected orders change nothing")


def test_a_map_with_overlapping_units_is_rejected():
    with pytest.raises(ValueError, match="shares its tile"):
        cb.load_map({"width": 5, "height": 5, "friends": [[1, 1]], "enemies": [[1, 1]]})


def test_log_linear_policy_keeps_its_errors_and_its_samples():
    with pytest.raises(ValueError, match="theta is not finite at component 0"):
        cb.simulate(np.full(27, np.inf), "map1", 2, np.random.default_rng(0))
    huge = np.zeros(27)
    huge[[0, 2]] = 1e308
    with pytest.raises(ValueError, match=r"the logit theta \. f overflows"):
        cb.simulate(huge, "map1", 2, np.random.default_rng(0))
    # the rows' log-probabilities are those of critique.policy.log_probs on copied rows
    s = engine.start(cb.MAP2, [np.random.default_rng(x) for x in range(6)])
    for _ in range(5):
        engine.step(s, np.random.default_rng(0).integers(0, 10, (6, 5)))
    X, mask = cb.features(s)
    theta = np.random.default_rng(4).normal(size=27)
    rows = mask.any(-1)
    np.testing.assert_array_equal(policies._log_probs(theta, X, mask, rows),
                                  log_probs(theta, X[rows], mask[rows]))


def test_a_kernel_cache_goes_when_a_file_it_depends_on_changes(tmp_path):
    callee = tmp_path / "features.py"
    callee.write_text("def _fill(): pass\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    files = [cache / "_kernels.log_linear_logits-275.py311.nbi",
             cache / "_kernels.log_linear_logits-275.py311.1.nbc"]
    other = cache / "_kernels._steps-78.py311.nbi"
    for f in [*files, other]:
        f.write_bytes(b"compiled")
    name = "_kernels.log_linear_logits"
    # no stamp yet: the cache may predate the stamp, so it goes
    assert drop_stale_cache(cache, name, (callee,))
    assert not any(f.exists() for f in files) and other.exists()
    for f in files:  # numba compiles and caches again
        f.write_bytes(b"compiled")
    assert not drop_stale_cache(cache, name, (callee,))
    assert all(f.exists() for f in files)
    callee.write_text("def _fill(): return 1\n")  # the callee is edited
    assert drop_stale_cache(cache, name, (callee,))
    assert not any(f.exists() for f in files) and other.exists()
    assert not drop_stale_cache(None, name, (callee,))  # caching off
    fresh = tmp_path / "fresh" / "__pycache__"  # a fresh clone: no cache folder yet
    assert not drop_stale_cache(fresh, name, (callee,))
    assert (fresh / f"{name}.sources").exists()


def test_every_cached_kernel_carries_the_stamp_of_the_kernel_sources():
    import hashlib
    import importlib

    import critique.kernels as learning
    from critique.softmax import _row_dots

    features, simulate = (importlib.import_module(f"critique.battle.{m}")
                          for m in ("features", "simulate"))

    digest = hashlib.sha256(b"".join(f.read_bytes() for f in kernel_sources())).hexdigest()
    names = {p.name for p in kernel_sources()}
    assert {"state.py", "ai.py", "features.py", "softmax.py", "kernels.py"} <= names
    lazy = [features._fill, _row_dots, policies._legal_rows, policies._gather, policies._sample,
            simulate._record]
    compiled = [_kernels._order, _kernels.order_all, _kernels._steps, _kernels.step_all,
                _kernels.step_all_parallel, _kernels.log_linear_logits,
                learning._weighted_row_sum, learning._one_trajectory,
                learning._trajectory_scores, *(k.compiled() for k in lazy)]
    for kernel in compiled:
        func = kernel.py_func
        stamp = (Path(kernel._cache._cache_path)
                 / f"{func.__module__.rsplit('.', 1)[-1]}.{func.__qualname__}.sources")
        assert stamp.read_text() == digest, stamp


_PLAY = """
import numpy as np
import critique.battle as cb
s = cb.start(cb.MAP1, [np.random.default_rng(0)])
hp = []
for orders in np.random.default_rng(1).integers(0, 10, (40, 1, 5)):
    cb.step(s, orders)
    hp.append(int(s.hp.sum()))
print(hp)
"""


@pytest.mark.slow
def test_an_edited_constant_of_the_rules_reaches_the_cached_engine(tmp_path):
    # a copy of the package with its numba caches; HIT_CYCLE is read only by the compiled
    # engine, which freezes it: numba alone would keep the cached loop after the edit
    package = tmp_path / "critique"
    shutil.copytree(Path(critique.__file__).parent, package)

    def play() -> str:
        return subprocess.run([sys.executable, "-c", _PLAY], cwd=tmp_path, check=True,
                              capture_output=True, text=True,
                              env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}).stdout

    before = play()
    state = package / "battle" / "state.py"
    text = state.read_text()
    line = "MOVE_CYCLES, BLOCKED_WAIT, SWING_CYCLES, HIT_CYCLE, RESCAN_CYCLES = 16, 10, 25, 10, 15"
    assert line in text
    state.write_text(text.replace(line, line[:-6] + "11, 15"))
    after = play()
    assert after != before
    assert play() == after  # and the recompiled engine is cached again
