"""Maps as data: the two fixed maps, random placements, custom maps and their validation."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import critique.battle as cb


def test_map1_and_map2_differ_only_in_start_positions():
    for m in (cb.MAP1, cb.MAP2):
        assert (m.width, m.height) == (36, 36)
        assert len(m.friends) == len(m.enemies) == 5
        assert all(0 <= x <= 4 for x, _ in m.friends)
        assert all(31 <= x <= 35 for x, _ in m.enemies)
    assert cb.MAP1.friends != cb.MAP2.friends and cb.MAP1.enemies != cb.MAP2.enemies
    assert cb.get_map("map1") is cb.MAP1 and cb.get_map(cb.MAP2) is cb.MAP2


def test_random_map_is_seeded_and_in_the_bands():
    a = cb.random_map(np.random.default_rng(4))
    b = cb.random_map(np.random.default_rng(4))
    c = cb.random_map(np.random.default_rng(5))
    assert a == b and a != c
    assert all(x <= 4 for x, _ in a.friends) and all(x >= 31 for x, _ in a.enemies)
    with pytest.raises(ValueError, match="rng"):
        cb.random_map(None)


def test_custom_map_from_dict_and_json(tmp_path):
    spec = {"name": "duel", "width": 12, "height": 3, "friends": [[0, 1]], "enemies": [[11, 1]]}
    path = tmp_path / "duel.json"
    path.write_text(json.dumps(spec))
    m = cb.load_map(path)
    assert m == cb.load_map(spec) == cb.get_map(str(path))
    assert cb.load_map(m.to_dict()) == m
    pos, present = m.placement()
    assert present.tolist() == [True] + [False] * 4 + [True] + [False] * 4
    assert pos[5].tolist() == [11, 1] and (pos[~present] == -1).all()
    r = cb.run(cb.focus_fire, m, 3, np.random.default_rng(0))
    assert (r.lengths > 0).all() and not r.timeouts.any()


@pytest.mark.parametrize("change, message", [
    ({"width": 1}, r"width must be an integer in \[2, 1024\]"),
    ({"width": 10**12}, r"width must be an integer in \[2, 1024\]; got 1000000000000"),
    ({"name": None}, "map name must be a string; got None"),
    ({"name": 5}, "map name must be a string; got 5"),
    ({"height": "9"}, "height must be an integer"),
    ({"friends": []}, "friends must list 1 to 5 units"),
    ({"enemies": [[9, 1]] * 6}, "enemies must list 1 to 5 units"),
    ({"friends": [[12, 1]]}, r"friends\[0\] = \[12, 1\] is off the 12 x 3 map"),
    ({"enemies": [[0, 1]]}, r"enemies\[0\] = \[0, 1\] shares its tile with friends\[0\]"),
    ({"friends": [[0, 1, 2]]}, r"friends\[0\] must be an \[x, y\] pair"),
    ({"friends": "0,1"}, "field 'friends' must be a list"),
    ({"colour": "red"}, r"unknown field\(s\) \['colour'\]"),
])
def test_bad_maps_raise_naming_the_field(change, message):
    spec = {"width": 12, "height": 3, "friends": [[0, 1]], "enemies": [[11, 1]], **change}
    with pytest.raises(ValueError, match=message):
        cb.load_map(spec)


def test_a_map_file_gives_each_field_once_and_is_a_file(tmp_path):
    twice = tmp_path / "twice.json"
    twice.write_text('{"width": 12, "width": 30, "height": 3, "friends": [[0, 1]], '
                     '"enemies": [[11, 1]]}')
    with pytest.raises(ValueError, match=r"twice\.json: field 'width' is given twice"):
        cb.load_map(twice)
    (tmp_path / "folder.json").mkdir()
    with pytest.raises(ValueError, match=r"folder\.json: is a folder"):
        cb.load_map(tmp_path / "folder.json")


def test_a_numpy_width_is_kept_as_a_python_int():
    m = cb.load_map({"width": np.int8(127), "height": np.int8(3), "friends": [[0, 1]],
                     "enemies": [[126, 1]]})
    assert type(m.width) is int and m.width == 127
    assert cb.run(cb.focus_fire, m, 1, np.random.default_rng(0)).lengths[0] > 0


def test_missing_field_and_unknown_name():
    with pytest.raises(ValueError, match=r"missing field\(s\) \['enemies'\]"):
        cb.load_map({"width": 4, "height": 4, "friends": [[0, 0]]})
    with pytest.raises(ValueError, match="unknown map 'map3'"):
        cb.get_map("map3")


def test_a_broken_map_file_is_named(tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text('{"width": 12, "height":')
    for call in (cb.load_map, cb.get_map, lambda p: cb.BattleEnv(map=str(p))):
        with pytest.raises(ValueError, match=re.escape(f"map file {broken}: not valid JSON")):
            call(broken)
    latin = tmp_path / "latin.json"
    latin.write_bytes('{"name": "caf\xe9"}'.encode("latin-1"))
    with pytest.raises(ValueError, match=re.escape(f"map file {latin}: not valid JSON")):
        cb.load_map(latin)
    wide = tmp_path / "wide.json"
    wide.write_text(json.dumps({"width": 1, "height": 3, "friends": [[0, 1]],
                                "enemies": [[0, 2]]}))
    with pytest.raises(ValueError, match=re.escape(f"map file {wide}: map 'custom': width")):
        cb.load_map(wide)
    short = tmp_path / "short.json"
    short.write_text("[1, 2]")
    with pytest.raises(ValueError, match=re.escape(f"map file {short}: a map must be a JSON")):
        cb.load_map(short)
    with pytest.raises(FileNotFoundError, match=r"missing\.json"):
        cb.load_map(tmp_path / "missing.json")
