"""The model as a Mesa 3 user would write it: Robot and Patch agents, a Model with a step.

An independent implementation of the same rules (MODEL.md), written from the model's
description and the configuration's defaults, not from the kernel: Python's ``random`` through
Mesa's ``model.random``, plain floats, agents in Mesa's AgentSet. It is what a researcher
would write instead of emoswarm, so the benchmark times it, and it is a second opinion on the
engine: its removed_pct distributions must match the engine's (benchmarks/run.py, and
tests/test_mesa_model.py).

Covered options: the configuration's defaults (directed.signal_lost = "live", graze.share =
"random", graze.on_exhausted = "settle") and the other values of those three; any release
points, scatter, patch groups, ranges, emotion steps, thresholds and boundary.
"""

from __future__ import annotations

import math

import mesa

from emoswarm.config import Config
from emoswarm.heuristics import Heuristic

RANDOM_SEARCH, DIRECTED_SEARCH, GRAZING, SHUT_DOWN = "random", "directed", "grazing", "shut down"


class Patch(mesa.Agent):
    """A circular patch of prey."""

    def __init__(self, model: SwarmModel, x: float, y: float, content: float) -> None:
        super().__init__(model)
        self.x, self.y, self.left = x, y, content


class Robot(mesa.Agent):
    """A forager with a container, hunger and loneliness."""

    def __init__(self, model: SwarmModel, x: float, y: float) -> None:
        super().__init__(model)
        cfg = model.config
        self.x, self.y = x, y
        self.behaviour = RANDOM_SEARCH
        self.hunger = cfg.hunger.initial
        self.loneliness = cfg.loneliness.initial
        self.load = 0.0
        self.target: tuple[float, float] | None = None
        self.patch: Patch | None = None
        self.grazed = False
        self.inviting = False

    def searching(self) -> bool:
        return self.behaviour in (RANDOM_SEARCH, DIRECTED_SEARCH)

    def listen_and_move(self) -> None:
        """Head for the nearest invite heard, else walk at random."""
        if not self.searching():
            return
        m = self.model
        nearest, best = None, m.config.invite.range**2
        for other in m.broadcasting:
            d2 = (other.x - self.x) ** 2 + (other.y - self.y) ** 2
            if d2 < best or (d2 == best and nearest is None):
                nearest, best = other, d2
        if nearest is not None:
            closer = True
            if self.behaviour == DIRECTED_SEARCH and m.commit:
                tx, ty = self.target
                closer = best < (tx - self.x) ** 2 + (ty - self.y) ** 2
            if closer:
                self.target = (nearest.x, nearest.y)
            self.behaviour = DIRECTED_SEARCH
        elif self.behaviour == DIRECTED_SEARCH and not m.commit:
            self.behaviour = RANDOM_SEARCH
        step = m.config.robots.step_length
        if self.behaviour == RANDOM_SEARCH:
            heading = m.random.uniform(0.0, 2.0 * math.pi)
            self.x += step * math.cos(heading)
            self.y += step * math.sin(heading)
        else:
            tx, ty = self.target
            d = math.hypot(tx - self.x, ty - self.y)
            if d <= step:
                self.x, self.y = tx, ty
            else:
                self.x += step * (tx - self.x) / d
                self.y += step * (ty - self.y) / d

    def detect(self) -> None:
        """Settle on the nearest patch with prey under the robot."""
        if not self.searching():
            return
        r2 = self.model.config.prey.radius**2
        on = [
            ((p.x - self.x) ** 2 + (p.y - self.y) ** 2, p.unique_id, p)
            for p in self.model.patches
            if p.left > 0 and (p.x - self.x) ** 2 + (p.y - self.y) ** 2 <= r2
        ]
        if on:
            self.patch = min(on, key=lambda e: (e[0], e[1]))[2]
            self.behaviour = GRAZING
        elif self.behaviour == DIRECTED_SEARCH and (self.x, self.y) == self.target:
            self.behaviour = RANDOM_SEARCH

    def update_emotions(self) -> None:
        if self.behaviour == SHUT_DOWN:
            return
        cfg = self.model.config
        h, lo = cfg.hunger, cfg.loneliness
        if self.grazed:
            company = sum(
                1
                for o in self.model.grazers
                if o is not self
                and (o.x - self.x) ** 2 + (o.y - self.y) ** 2 <= lo.company_radius**2
            )
            self.hunger -= h.step_down
            alone = company < lo.company_count
            self.loneliness += lo.step_up if alone else -lo.step_down
        else:
            self.hunger += h.step_up
            self.loneliness += lo.step_up
        self.hunger = min(100.0, max(1.0, self.hunger))
        self.loneliness = min(100.0, max(1.0, self.loneliness))

    def decide_invite(self) -> None:
        self.inviting = (
            self.grazed
            and self.behaviour == GRAZING
            and self.model.heuristic.invites(self.hunger, self.loneliness)
        )


class SwarmModel(mesa.Model):
    """One run of the foraging swarm: config + heuristic + seed."""

    def __init__(self, config: Config, heuristic: Heuristic, seed: int) -> None:
        super().__init__(seed=seed)
        self.config, self.heuristic = config, heuristic
        self.commit = config.directed.signal_lost == "commit"
        self.patches = self._place_prey()
        self.robots = self._release()
        self.broadcasting: list[Robot] = []
        self.grazers: list[Robot] = []
        self.removed = 0.0
        self.invite_steps = 0

    def _place_prey(self) -> list[Patch]:
        cfg = self.config
        r = cfg.prey.radius
        lo = r if cfg.prey.inside else 0.0
        hi = cfg.field.size - lo
        patches: list[Patch] = []
        for group in cfg.prey.patches:
            for _ in range(group.count):
                while True:
                    x, y = self.random.uniform(lo, hi), self.random.uniform(lo, hi)
                    if cfg.prey.overlap or all(
                        (p.x - x) ** 2 + (p.y - y) ** 2 >= 4 * r * r for p in patches
                    ):
                        break
                patches.append(Patch(self, x, y, group.content))
        return patches

    def _release(self) -> list[Robot]:
        cfg = self.config
        n, points = cfg.robots.count, cfg.release_points
        robots = []
        for i in range(n):
            x, y = points[i * len(points) // n]
            if cfg.release.scatter > 0:
                rad = cfg.release.scatter * math.sqrt(self.random.random())
                ang = self.random.uniform(0.0, 2.0 * math.pi)
                x, y = x + rad * math.cos(ang), y + rad * math.sin(ang)
            robots.append(Robot(self, x, y))
        return robots

    def step(self) -> None:
        robots = self.agents_by_type[Robot]
        robots.do("listen_and_move")
        robots.do("detect")
        self.graze()
        robots.do("update_emotions")
        robots.do("decide_invite")
        self.broadcasting = [r for r in self.robots if r.inviting]
        self.invite_steps += len(self.broadcasting)

    def graze(self) -> None:
        """Each patch serves its settled robots; when short, in a random order each step."""
        cfg = self.config.robots
        share_random = self.config.graze.share == "random"
        on: dict[Patch, list[Robot]] = {}
        for r in self.robots:
            r.grazed = False
            if r.behaviour == GRAZING:
                on.setdefault(r.patch, []).append(r)
        for patch, group in on.items():
            wants = [min(cfg.graze_rate, cfg.capacity - r.load) for r in group]
            if sum(wants) > patch.left:
                order = list(group)
                if share_random:
                    self.random.shuffle(order)
                for r in order:
                    self._take(r, patch, min(cfg.graze_rate, cfg.capacity - r.load, patch.left))
            else:
                for r, want in zip(group, wants, strict=True):
                    self._take(r, patch, want)
        self.grazers = [r for r in self.robots if r.grazed]
        search = self.config.graze.on_exhausted == "search"
        for r in self.robots:
            if r.behaviour != GRAZING:
                continue
            if r.load >= cfg.capacity:
                r.behaviour = SHUT_DOWN
            elif search and not r.grazed and r.patch.left <= 0:
                r.behaviour, r.patch = RANDOM_SEARCH, None

    def _take(self, robot: Robot, patch: Patch, amount: float) -> None:
        if amount > 0:
            robot.load += amount
            patch.left -= amount
            self.removed += amount
            robot.grazed = True


def run_mesa(config: Config, heuristic: Heuristic, seed: int) -> dict[str, float]:
    """One run: prey removed (and as a percentage of the total), robot-steps of inviting."""
    model = SwarmModel(config, heuristic, seed)
    for _ in range(config.steps):
        model.step()
    return {
        "prey_removed": model.removed,
        "removed_pct": 100.0 * model.removed / config.prey_total,
        "invite_steps": float(model.invite_steps),
    }
