"""The benchmark's seeded random moves: reproducible, inside the joint ranges less the margin, long enough."""

from __future__ import annotations

import math

from puma_plant.params import load_puma600

from orchestrator.bench.nmtf_plus import random_moves

ARM = load_puma600()


def test_the_same_seed_gives_the_same_moves_and_another_seed_others() -> None:
    a, b, c = random_moves(12, 1), random_moves(12, 1), random_moves(12, 2)
    assert [(m.move.q0, m.move.q_target) for m in a] == [(m.move.q0, m.move.q_target) for m in b]
    assert [m.move.q0 for m in a] != [m.move.q0 for m in c]
    assert a[0].move.q0 == (-1.9782798190096207, 0.0058079601413663084, 2.7677675787221085)  # random.Random is portable


def test_moves_respect_margin_minimum_size_and_alternate_the_full_load() -> None:
    margin = math.radians(5.0)
    for i, m in enumerate(random_moves(40, 7)):
        for q in (m.move.q0, m.move.q_target):
            assert all(lo + margin <= v <= hi - margin for v, lo, hi in zip(q, ARM.q_min, ARM.q_max, strict=True))
        assert max(abs(a - b) for a, b in zip(m.move.q0, m.move.q_target, strict=True)) >= math.radians(10.0)
        load = ARM.full_load_mass if i % 2 else 0.0
        assert m.plant.payload_mass == m.controller.model_payload_mass == load
