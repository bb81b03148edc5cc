"""An independent, slow, cycle-by-cycle implementation of the battle rules (one battle).

Written unit by unit in plain Python with count-down timers, as the rules are
stated in ``critique/battle/engine.py``; the tests compare it with the batched,
event-skipping engine. It shares nothing with the engine but the constants.
"""

from __future__ import annotations

import math

OFFSETS = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]
IDLE, MOVE, SWING, WAIT = 0, 1, 2, 3


class ReferenceBattle:
    """One battle; ``pos`` list of [x, y] per slot, ``alive`` list of bools, ``damage`` stream."""

    def __init__(self, width, height, pos, alive, damage):
        self.W, self.H = width, height
        self.pos = [list(p) for p in pos]
        self.alive = list(alive)
        self.hp = [60 if a else 0 for a in alive]
        self.target = [-1] * 10
        self.mode = [IDLE] * 10
        self.ready_in = [0 if a else None for a in alive]  # cycles until the unit acts
        self.hit_in = [None] * 10  # cycles until its pending hit lands
        self.swing_target = [-1] * 10
        self.damage = list(damage)
        self.hits = 0
        self.over = False
        self.cycle = 0

    def occupied(self, x, y):
        return any(self.alive[i] and self.pos[i] == [x, y] for i in range(10))

    def live_target(self, u):
        k = self.target[u]
        return k >= 0 and self.alive[k]

    def dist(self, i, k):
        dx, dy = self.pos[i][0] - self.pos[k][0], self.pos[i][1] - self.pos[k][1]
        return math.isqrt(dx * dx + dy * dy)

    def acquire(self, u):
        reach = 4 if u < 5 else 6
        foes = range(5, 10) if u < 5 else range(5)
        best = None
        for k in foes:
            if self.alive[k] and self.dist(u, k) <= reach:
                key = (self.dist(u, k), self.hp[k], k)
                best = key if best is None or key < best else best
        return -1 if best is None else best[2]

    def order(self, actions):
        if self.over:
            return
        for u in range(5):
            a = int(actions[u])
            if self.alive[u] and 0 <= a < 10 and a != u and self.alive[a]:
                self.target[u] = a
                if self.mode[u] == IDLE:
                    self.ready_in[u] = 0

    def run_cycle(self):
        if self.over:
            return
        # 1. hits
        landed = []
        for u in range(10):
            if self.alive[u] and self.hit_in[u] == 0:
                self.hit_in[u] = None
                k = self.swing_target[u]
                if self.alive[k]:
                    self.hp[k] -= self.damage[self.hits % len(self.damage)]
                    self.hits += 1
                    landed.append((u, k))
        for u, k in landed:
            if ((u < 5) != (k < 5) and self.mode[k] == IDLE and self.hp[k] > 0
                    and not self.live_target(k)):
                self.target[k] = u
                self.ready_in[k] = 0
        for k in range(10):
            if self.alive[k] and self.hp[k] <= 0:
                self.alive[k], self.hp[k] = False, 0
                self.ready_in[k] = self.hit_in[k] = None
                self.mode[k], self.target[k] = IDLE, -1
        if not any(self.alive[:5]) or not any(self.alive[5:]):
            self.over = True
            return
        # 2. ready units act on a common snapshot
        acting = [u for u in range(10) if self.alive[u] and self.ready_in[u] == 0]
        for u in acting:
            if not self.live_target(u):
                self.target[u] = self.acquire(u)
        claims = {}
        plans = {}
        for u in acting:
            k = self.target[u]
            if k < 0:
                plans[u] = ("idle",)
            elif self.dist(u, k) <= 1:
                plans[u] = ("swing", k)
            else:
                dest = self.plan_step(u, k)
                if dest is not None and dest not in claims:
                    claims[dest] = u
                plans[u] = ("move", dest)
        for u in acting:
            plan = plans[u]
            if plan[0] == "idle":
                self.mode[u], self.ready_in[u] = IDLE, 15
            elif plan[0] == "swing":
                self.mode[u], self.ready_in[u] = SWING, 25
                self.hit_in[u], self.swing_target[u] = 10, plan[1]
            elif plan[1] is not None and claims[plan[1]] == u:
                self.pos[u] = list(plan[1])
                self.mode[u], self.ready_in[u] = MOVE, 16
            else:
                self.mode[u], self.ready_in[u] = WAIT, 10
        # 3. time passes
        for u in range(10):
            if self.ready_in[u] is not None:
                self.ready_in[u] -= 1
            if self.hit_in[u] is not None:
                self.hit_in[u] -= 1
        self.cycle += 1

    def free(self, x, y):
        return 0 <= x < self.W and 0 <= y < self.H and not self.occupied(x, y)

    def plan_step(self, u, k):
        (px, py), (qx, qy) = self.pos[u], self.pos[k]
        goal, best = (qx, qy), None
        for dx, dy in OFFSETS:
            gx, gy = qx + dx, qy + dy
            if self.free(gx, gy):
                d = (gx - px) ** 2 + (gy - py) ** 2
                if best is None or d < best:
                    goal, best = (gx, gy), d
        cur = (px - goal[0]) ** 2 + (py - goal[1]) ** 2
        dest, best = None, cur
        for dx, dy in OFFSETS:
            nx, ny = px + dx, py + dy
            d = (nx - goal[0]) ** 2 + (ny - goal[1]) ** 2
            if self.free(nx, ny) and d < best:
                dest, best = (nx, ny), d
        return dest
