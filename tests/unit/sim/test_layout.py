"""The procedural generator: deterministic, connected, the sizes the presets promise."""

import pytest

from dgmem.common.errors import SceneError
from dgmem.services.actor.sim.layout import generate_layout
from dgmem.services.actor.sim.presets import PRESETS, get_preset


def _rooms(layout):
    return [r for r in layout.rooms if r.kind == "room"]


def test_eight_presets_spanning_two_to_twelve_plus_rooms():
    assert len(PRESETS) == 8
    sizes = {name: len(_rooms(generate_layout(p))) for name, p in PRESETS.items()}
    assert sizes["studio"] == 2
    assert max(sizes.values()) >= 12
    assert len(set(sizes.values())) >= 5, sizes


@pytest.mark.parametrize("name", list(PRESETS))
def test_deterministic_for_a_seed_and_different_across_seeds(name):
    p = get_preset(name)
    a, b = generate_layout(p), generate_layout(p)
    assert a.rooms == b.rooms and a.doors == b.doors and a.walls == b.walls
    assert a.spawn == b.spawn
    c = generate_layout(p, seed=p.seed + 1)
    assert (c.rooms, c.doors, c.spawn) != (a.rooms, a.doors, a.spawn)


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize("seed", [None, 1, 2, 3])
def test_doors_connect_every_room(name, seed):
    layout = generate_layout(get_preset(name), seed)
    adj = {r.id: set() for r in layout.rooms}
    for d in layout.doors:
        adj[d.a].add(d.b)
        adj[d.b].add(d.a)
    seen, todo = {0}, [0]
    while todo:
        for n in adj[todo.pop()]:
            if n not in seen:
                seen.add(n)
                todo.append(n)
    assert seen == set(adj), f"rooms {set(adj) - seen} unreachable"


def test_doors_cut_gaps_in_both_rooms_walls():
    layout = generate_layout(get_preset("apartment"))
    d = layout.doors[0]
    for w in layout.walls:
        if w.room not in (d.a, d.b):
            continue
        # no wall skin may cover the door centre
        inside = abs(w.cx - d.x) < w.hx and abs(w.cy - d.y) < w.hy
        assert not inside, (w, d)


def test_unknown_preset_names_the_known_ones():
    with pytest.raises(SceneError, match="unknown preset 'castle'.*studio"):
        get_preset("castle")
