"""Game-cycle mechanics of the engine: hits, damage, walking, tiles, swings, death, targeting."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from critique.battle import ai, engine, get_map, load_map
from critique.battle.engine import advance, order, start, step
from critique.battle.state import IDLE, NEVER, SWING, WAIT

NO_ORDERS = np.full((1, 5), -1)


def duel(seeds):
    """1 vs 1 side by side on a 12 x 3 map at cycle 0, the friend ordered to attack."""
    m = load_map({"width": 12, "height": 3, "friends": [[0, 1]], "enemies": [[1, 1]]})
    s = start(m, [np.random.default_rng(x) for x in seeds])
    order(s, np.tile([5, -1, -1, -1, -1], (len(seeds), 1)))
    return s


def place(s, u, x, y, b=0):
    """Teleport unit ``u`` of battle ``b`` to tile (x, y), keeping the occupancy grid right."""
    s.grid[b, s.cell(*s.pos[b, u])] = 0
    s.pos[b, u] = [x, y]
    s.grid[b, s.cell(x, y)] = u + 1


def hits_cycle_by_cycle(s, cycles=600):
    """Run one cycle at a time; return per battle the (cycle, victim, damage) of every hit."""
    events = [[] for _ in range(s.batch)]
    for _ in range(cycles):
        hp = s.hp.copy()
        advance(s, 1)
        for b, k in zip(*np.nonzero(s.hp < hp), strict=True):
            events[b].append((int(s.cycle[b]) - 1, int(k), int(hp[b, k] - s.hp[b, k])))
    return events


def test_duel_takes_9_to_15_hits_25_cycles_apart():
    s = duel(range(20))
    events = hits_cycle_by_cycle(s)
    assert s.done.all(), "every duel must end within 620 cycles"
    for b, ev in enumerate(events):
        loser = 0 if not s.alive[b, 0] else 5
        on_loser = [c for c, k, _ in ev if k == loser]
        assert 9 <= len(on_loser) <= 15, f"battle {b}: loser took {len(on_loser)} hits"
        for victim in (0, 5):
            times = np.array([c for c, k, _ in ev if k == victim])
            assert (np.diff(times) == 25).all(), f"battle {b}: hits on {victim} at {times}"
        # both swing from cycle 0, so the friend's hits land at 10, 35, 60, ...
        assert [c for c, k, _ in ev if k == 5][:3] == [10, 35, 60]


def test_damage_is_uniform_on_4_to_7():
    s = duel(range(200))
    s.hp[:, [0, 5]] = 1000  # no deaths, so no hit is cut short by the victim's HP
    damage = np.array([d for ev in hits_cycle_by_cycle(s) for _, _, d in ev])
    assert set(np.unique(damage)) == {4, 5, 6, 7}
    counts = np.bincount(damage, minlength=8)[4:]
    assert counts.sum() == 200 * 2 * 24, "24 hits each in 600 cycles"
    p = stats.chisquare(counts).pvalue  # significance level 0.001, fixed seeds
    assert p > 0.001, f"damage counts {counts} not uniform on 4..7 (chi-square p = {p:.2g})"
    assert 5.3 < damage.mean() < 5.7


def test_walking_10_tiles_takes_160_cycles():
    # Friend 0 walks to friend 1, 11 tiles away: 10 steps, then the first swing.
    m = load_map({"width": 40, "height": 3, "friends": [[0, 1], [11, 1]], "enemies": [[39, 1]]})
    s = start(m, [np.random.default_rng(0)])
    order(s, np.array([[1, -1, -1, -1, -1]]))
    xs, swing_start = [], None
    for c in range(200):
        advance(s, 1)
        xs.append(int(s.pos[0, 0, 0]))
        if swing_start is None and s.mode[0, 0] == SWING:
            swing_start = c
    assert swing_start == 160, f"first swing at cycle {swing_start}"
    assert xs[159] == 10
    assert [xs[16 * i] for i in range(10)] == list(range(1, 11)), "one tile every 16 cycles"


def test_blocked_unit_waits_10_cycles():
    # Friend 0 in a dead end of a 3-wide corridor: its only way forward is taken.
    m = load_map({"width": 6, "height": 2, "friends": [[0, 0], [1, 0], [1, 1]],
                  "enemies": [[5, 0]]})
    s = start(m, [np.random.default_rng(0)])
    s.target[0, 0] = 5
    s.ready[0, 1:3] = NEVER  # friends 1 and 2 stand still
    advance(s, 1)
    assert s.mode[0, 0] == WAIT and s.ready[0, 0] == 10


@pytest.mark.parametrize("mirror", [False, True])
def test_two_units_wanting_the_same_tile_lowest_slot_wins(mirror):
    # Both friends step toward the goal tile (1, 3) and both pick (1, 1).
    friends = [[0, 0], [2, 0]]
    enemies = [[2, 4], [0, 4]]
    if mirror:
        friends, enemies = friends[::-1], enemies[::-1]
    s = start(load_map({"width": 3, "height": 5, "friends": friends, "enemies": enemies}),
              [np.random.default_rng(0)])
    order(s, np.array([[5, 6, -1, -1, -1]]))
    advance(s, 1)
    assert s.pos[0, 0].tolist() == [1, 1], "slot 0 takes the contested tile"
    assert s.pos[0, 1].tolist() == friends[1] and s.mode[0, 1] == WAIT and s.ready[0, 1] == 10


def random_battles(seeds, steps, check=None):
    """Random orders on map1 (illegal ones included), cycle by cycle; ``check(s, before)``."""
    s = start(get_map("map1"), [np.random.default_rng(x) for x in seeds])
    rng = np.random.default_rng(99)
    for _ in range(steps):
        actions = rng.integers(-1, 10, (s.batch, 5))
        toward = rng.random((s.batch, 5)) < 0.5
        actions[toward] = 5 + rng.integers(0, 5, toward.sum())  # mostly toward the enemies
        order(s, actions)
        for _ in range(20):
            before = s.copy()
            advance(s, 1)
            if check is not None:
                check(s, before)
        if s.done.all():
            break
    return s


def test_no_two_units_share_a_tile_and_grid_is_consistent():
    def check(s, _):
        for b in range(s.batch):
            live = np.nonzero(s.alive[b])[0]
            tiles = {tuple(s.pos[b, u]) for u in live}
            assert len(tiles) == len(live), f"battle {b} cycle {s.cycle[b]}: shared tile"
            cells = [s.cell(*s.pos[b, u]) for u in live]
            assert (s.grid[b, cells] == live + 1).all() and (s.grid[b] > 0).sum() == len(live)
            assert (s.grid[b] < 0).sum() == 2 * (s.width + s.height) + 4, "border intact"
    random_battles(range(6), 60, check=check)


def test_swing_is_never_interrupted_and_dead_units_never_act():
    started, swings = {}, []

    def check(s, before):
        new = (s.mode == SWING) & (s.hit_at != before.hit_at) & (s.hit_at < NEVER)
        for b, u in zip(*np.nonzero(new), strict=True):
            started[(b, u)] = int(s.cycle[b]) - 1
            swings.append((b, u))
        for (b, u), c in list(started.items()):
            age = int(s.cycle[b]) - 1 - c
            if not s.alive[b, u] or s.done[b]:
                del started[(b, u)]
            elif age < 25:
                assert s.mode[b, u] == SWING, f"swing of {u} interrupted after {age} cycles"
                assert (tuple(s.pos[b, u]) == tuple(before.pos[b, u]))
                assert s.hit_at[b, u] == (c + 10 if age < 10 else NEVER)
            else:
                del started[(b, u)]
        dead = ~before.alive
        assert (s.pos[dead] == before.pos[dead]).all(), "a dead unit moved"
        assert (s.hp[dead] == 0).all() and (s.ready[dead] == NEVER).all()
        assert (s.hit_at[dead] == NEVER).all()
        dead_now = np.broadcast_to(~s.alive[:, None, :], (s.batch, 5, 10))
        assert not engine.legal_targets(s)[dead_now].any(), "a dead unit is a legal target"

    s = random_battles(range(4), 150, check=check)
    assert (~s.alive).any(), "the test must see some deaths"
    assert len(swings) > 100, f"only {len(swings)} swings seen"


def test_built_in_target_is_nearest_then_lowest_hp_then_lowest_slot():
    # Enemy slot 5 at (10, 10); friends at tile distance 3, 3, 3, 5 and 2 (isqrt).
    m = load_map({"width": 20, "height": 20,
                  "friends": [[7, 10], [10, 13], [13, 10], [14, 14], [12, 10]],
                  "enemies": [[10, 10]]})
    s = start(m, [np.random.default_rng(0)])
    s.hp[0, :5] = [30, 20, 20, 5, 60]
    b, u = np.array([0]), np.array([5])
    assert ai.nearest_opponent(s.pos, s.hp, s.alive, b, u, 6)[0] == 4, "nearest (dist 2) first"
    s.alive[0, 4] = False
    # friends 0, 1, 2 at distance 3: lowest HP is 20 (slots 1 and 2): lowest slot wins.
    assert ai.nearest_opponent(s.pos, s.hp, s.alive, b, u, 6)[0] == 1
    s.hp[0, 2] = 19
    assert ai.nearest_opponent(s.pos, s.hp, s.alive, b, u, 6)[0] == 2
    assert ai.nearest_opponent(s.pos, s.hp, s.alive, b, u, 2)[0] == -1, "out of reach"


def test_enemy_reacts_within_6_and_keeps_its_target_until_it_dies():
    m = load_map({"width": 20, "height": 3, "friends": [[0, 1], [10, 0]],
                  "enemies": [[17, 1]]})
    s = start(m, [np.random.default_rng(0)])
    step(s, NO_ORDERS)
    assert s.target[0, 5] == -1, "friend 1 is 7 tiles away: the enemy stays idle"
    place(s, 1, 11, 0)
    step(s, NO_ORDERS)  # the enemy rescans every 15 cycles
    assert s.target[0, 5] == 1
    ex, ey = s.pos[0, 5]
    place(s, 0, ex + 1, 1 if ey != 1 else 2)  # a nearer friend: the enemy keeps its target
    for _ in range(3):
        step(s, NO_ORDERS)
        assert s.target[0, 5] == 1


@pytest.mark.parametrize("second_enemy, expected", [(8, 6), (16, -1)])
def test_friend_whose_target_died_takes_nearest_enemy_within_4_else_holds(second_enemy, expected):
    m = load_map({"width": 20, "height": 3, "friends": [[5, 1]],
                  "enemies": [[6, 1], [second_enemy, 1]]})
    s = start(m, [np.random.default_rng(0)])
    s.hp[0, 5] = 1  # dies to the first hit, at cycle 10
    order(s, np.array([[5, -1, -1, -1, -1]]))
    advance(s, 26)  # the friend is ready again at cycle 25
    assert not s.alive[0, 5]
    assert s.target[0, 0] == expected
    if expected < 0:
        assert s.mode[0, 0] == IDLE and s.ready[0, 0] == 25 + 15, "rescans in 15"
        assert (s.pos[0, 0] == [5, 1]).all(), "holds its ground"


@pytest.mark.parametrize("bad", [np.zeros((1, 5)), np.zeros((1, 4), dtype=int)])
def test_step_rejects_bad_actions(bad):
    s = start(load_map({"width": 4, "height": 4, "friends": [[0, 0]], "enemies": [[3, 3]]}),
              [np.random.default_rng(0)])
    with pytest.raises(ValueError, match="actions must be"):
        step(s, bad)
