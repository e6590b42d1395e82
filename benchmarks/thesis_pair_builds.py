"""The thesis pair (nominal NMPC active, DO-NMPC in shadow; scenarios/thesis_nmpc.toml) in lockstep on the generic
and on the AVX2/FMA HPIPM + BLASFEO (cosim/blasfeo.py), in each fleet (in-process sequential, in-process with the
shadow on a thread, Zenoh processes), build and fleet alternating (benchmarks/fleet.py ``bench_builds``).
Target: in-process real-time factor ≥ 2× the generic build's (median of the per-repeat ratios).
``python -m benchmarks.thesis_pair_builds [DURATION REPEATS]`` -> benchmarks/results/thesis_pair_builds.json
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import write_result
from benchmarks.fleet import bench_builds

TARGET_RATIO = 2.0


def main(duration: float = 6.0, repeats: int = 3) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="cosim-bench-builds-") as tmp:
        result: dict[str, Any] = bench_builds(duration, repeats, Path(tmp))
    result["description"] = __doc__.strip().splitlines()[0]
    result["target_inprocess_rtf_ratio"] = TARGET_RATIO
    result["meets"] = min(result["inprocess"]["rtf_ratio"], result["inprocess_concurrent"]["rtf_ratio"]) >= TARGET_RATIO
    path = write_result("thesis_pair_builds", result)
    for v in ("inprocess", "inprocess_concurrent", "zenoh"):
        r = result[v]
        print(f"thesis pair {v}: x{r['generic']['real_time_factor']:.2f} real time on the generic BLASFEO, "
              f"x{r['avx2']['real_time_factor']:.2f} on AVX2/FMA (x{r['rtf_ratio']:.2f}, median of per-repeat ratios)")
    print(f"-> {path}")
    return result


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:2]), *(int(a) for a in sys.argv[2:3]))
