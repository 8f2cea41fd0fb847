"""Fuzzed readers: C3D, TRC, STO/MOT, .osim and ExternalLoads XML, and the TOML files (study
config, muscle map, IK tasks) spoiled by a few random edits each (:mod:`fuzzing`). A reader
reads the file or refuses it with a HistactError; nothing else may come out. Bounded: a few
dozen examples per reader, no deadline (the machine is shared); the long run is
benchmarks/bench_fuzz.py."""

from __future__ import annotations

import pytest
from fuzzing import KINDS, make_targets, mutate, read_spoiled
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

EDITS = st.lists(
    st.tuples(
        st.sampled_from(KINDS),
        st.floats(0.0, 1.0, allow_nan=False),
        st.integers(0, 2**16),
    ),
    min_size=1,
    max_size=4,
)
EXAMPLES = {"osim": 25}  # a model load takes 0.2 s; the others are fast

_TARGETS: dict = {}


@pytest.fixture(scope="module")
def targets(tmp_path_factory):
    _TARGETS.update(make_targets(tmp_path_factory.mktemp("fuzz_seeds")))
    return _TARGETS


def test_the_seeds_are_read(targets, tmp_path):
    for target in targets.values():
        assert read_spoiled(target, target.seed.read_bytes(), tmp_path) == "read", target.name


@pytest.mark.parametrize(
    "name",
    ["c3d", "trc", "mot", "sto_grf", "osim", "external_loads_xml", "study_toml",
     "muscle_map_toml", "ik_tasks_toml"],
)  # fmt: skip
def test_a_spoiled_file_is_read_or_refused(name, targets, tmp_path_factory):
    target = targets[name]
    seed = target.seed.read_bytes()
    folder = tmp_path_factory.mktemp(f"fuzz_{name}")

    @settings(
        max_examples=EXAMPLES.get(name, 60),
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )
    @given(edits=EDITS)
    def spoiled(edits):
        assert read_spoiled(target, mutate(seed, edits, text=target.text), folder) in (
            "read",
            "refused",
        )

    spoiled()
