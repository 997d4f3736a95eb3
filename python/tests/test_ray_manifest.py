"""posefm.ray's manifest checks and chunk ranges, without a cluster (tests/ray/cluster.py runs
one in CI)."""

import json
import re

import pytest

ray_module = pytest.importorskip("posefm.ray")


def manifest(tmp_path, m):
    p = tmp_path / "manifest.json"
    p.write_text(json.dumps(m))
    return p


def test_a_manifest_names_what_is_wrong(tmp_path):
    good = {"weights": "w.safetensors", "sequences": [{"name": "a", "input": ["--images", "a"]}]}
    assert ray_module.load_manifest(manifest(tmp_path, good))[1][0].input == ["--images", "a"]
    bad = [
        ({"sequences": good["sequences"]}, '"weights"'),
        ({"weights": "w", "sequences": []}, '"sequences" must list'),
        ({"weights": "w", "sequences": [{"input": []}]}, 'sequences[0] needs a "name"'),
        ({"weights": "w", "sequences": [{"name": "../x", "input": []}]}, "plain folder name"),
        ({"weights": "w", "sequences": [{"name": "a", "input": "--images a"}]}, "list of strings"),
        ({"weights": "w", "sequences": [{"name": "a", "input": [], "chunk": 0}]}, '"chunk"'),
        ({"weights": "w", "sequences": [{"name": "a", "input": [], "options": ["-o", "x"]}]}, "-o"),
        ({"weights": "w", "chunk": 5, "sequences": [{"name": "a", "input": [], "options": ["--frames", "0:9"]}]}, "--frames"),
        ({"weights": "w", "sequences": [{"name": "a", "input": []}, {"name": "a", "input": []}]}, "two sequences"),
        ({"weights": "w", "sequences": [{"name": "a", "input": [], "chunk": 2, "options": ["--save-flow"]}]}, "--save-flow is for whole"),
        ({"weights": "w", "sequences": [{"name": "a", "input": [], "options": ["--out=x"]}]}, "--out is the manifest's"),
        ({"weights": "w", "sequences": [{"name": "a", "input": [], "options": ["--stride", "x"]}]}, "--stride takes"),
        ({"weights": "w", "sequences": [{"name": "summary.csv", "input": []}]}, "plain folder name"),
    ]
    for m, words in bad:
        with pytest.raises(ray_module.ManifestError, match=re.escape(words)):
            ray_module.load_manifest(manifest(tmp_path, m))


@pytest.mark.parametrize(
    "frames,chunk,options,ranges",
    [
        (7, 2, [], ["0:3", "2:5", "4:7"]),
        (5, 2, [], ["0:3", "2:5"]),
        (4, 10, [], ["0:4"]),
        # --stride 2: a pair spans two source frames; the last kept frame is 4 of 0..5.
        (6, 1, ["--stride", "2"], ["0:3", "2:5"]),
        (7, 1, ["--stride", "2"], ["0:3", "2:5", "4:7"]),
    ],
)
def test_chunks_overlap_by_one_frame(frames, chunk, options, ranges):
    seq = ray_module.Sequence("a", [], options, chunk)
    assert ray_module._chunks(seq, frames) == ranges


def test_flags_with_an_equals_sign_count_too(tmp_path):
    m = {"weights": "w", "sequences": [{"name": "a", "input": [], "chunk": 1, "options": ["--stride=2"]}]}
    [seq] = ray_module.load_manifest(manifest(tmp_path, m))[1]
    assert seq.options == ["--stride", "2"]
    assert ray_module._chunks(seq, 7) == ["0:3", "2:5", "4:7"]
