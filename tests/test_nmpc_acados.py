"""acados beside our RTI (benchmarks/nmpc_acados.py). acados is optional: without build/acados-venv
(``make bench-acados`` creates it) only the turn-taking protocol is tested and the rest skips."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import nmpc_acados
from benchmarks.acados import ours, protocol, venv
from benchmarks.nmpc_shadow import SETTLE, record
from cosim import blasfeo

needs_acados = pytest.mark.skipif(not venv.ready(), reason="no acados environment (make bench-acados creates it)")


def test_protocol_runs_each_block_once_and_stops() -> None:
    seen: list[int] = []
    answers = io.StringIO()
    protocol.serve(seen.append, answers, io.StringIO("run 0 3\nrun 3 5\nbogus\nstop\nrun 5 6\n"))
    assert seen == [0, 1, 2, 3, 4]
    assert answers.getvalue().splitlines() == ["ready", "ok", "ok", "error unknown command 'bogus'"]


@needs_acados
def test_acados_model_is_ours(tmp_path: Path) -> None:
    c = ours.controller("generic")
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(ours.spec(c)))
    diffs = nmpc_acados.check_model(c, spec, tmp_path)
    assert max(diffs.values()) < 1e-12, diffs


@needs_acados
@pytest.mark.skipif(blasfeo.choice(env="avx2")[0] != "avx2", reason="no AVX2/FMA build on this machine")
def test_replay_first_inputs_agree(tmp_path: Path) -> None:
    """All four workers through a short replay: ours on both builds agree to 1e-9, acados to its tolerance."""
    measurements, _, _, _ = record(1.6)
    c = ours.controller("generic")
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(ours.spec(c)))
    np.savez(tmp_path / "replay.npz", **ours.replay_inputs(c, measurements))  # type: ignore[arg-type]
    per = nmpc_acados.summarise(nmpc_acados.interleave(len(measurements), spec, tmp_path / "replay.npz", tmp_path))
    assert all(e["call"]["n"] == len(measurements) - SETTLE and e["failed_ticks"] == 0 for e in per.values())
    assert per["ours/avx2"]["u0_relative_change"] < 1e-9
    assert per["acados/matched"]["u0_relative_change"] < 1e-3
    assert abs(per["acados/matched"]["iterations_mean"] - per["ours/avx2"]["iterations_mean"]) < 0.2
