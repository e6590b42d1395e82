"""The FMU's seeded normals (fmus/src/prng.h, ziggurat over splitmix64) against their Python twin
(cosim/fmu/prng.py): the C generator, compiled here from the built FMU's own sources, gives the twin's bits, and
the twin's draws are standard normal."""

from __future__ import annotations

import math
import struct
import subprocess
import zipfile
from pathlib import Path

import numpy as np
from scipy import stats

from cosim.fmu.build import _compiler
from cosim.fmu.prng import (
    STREAM_SENSOR,
    STREAM_TURBULENCE,
    ZIGGURAT_LAYERS,
    ZIGGURAT_R,
    ZIGGURAT_V,
    stream,
    ziggurat_tables,
)

HARNESS = r"""
#include <stdio.h>
#include "prng.h"
int main(int argc, char **argv) {
    int seed = atoi(argv[1]), n = atoi(argv[3]), k;
    uint64_t s = prng_stream_seed(seed, (uint64_t)atoi(argv[2]));
    for (k = 0; k < n; k++) { double z = prng_normal(&s); fwrite(&z, sizeof z, 1, stdout); }
    return 0;
}
"""


def _c_normals(fmu_path: Path, tmp: Path, seed: int, purpose: int, n: int) -> list[float]:
    with zipfile.ZipFile(fmu_path) as z:
        for name in ("sources/prng.h", "sources/mr_layout.h", "sources/mr_layout.c"):
            (tmp / Path(name).name).write_bytes(z.read(name))
    (tmp / "harness.c").write_text("#include <stdlib.h>\n" + HARNESS)
    exe = tmp / "harness"
    subprocess.run([_compiler(), "-O2", "-std=c99", "-I", str(tmp), str(tmp / "harness.c"), str(tmp / "mr_layout.c"),
                    "-o", str(exe), "-lm"], check=True, capture_output=True)
    out = subprocess.run([str(exe), str(seed), str(purpose), str(n)], check=True, capture_output=True).stdout
    return list(struct.unpack(f"{n}d", out))


def test_the_fmu_generator_gives_the_twins_bits(fmu_path: Path, tmp_path: Path) -> None:
    n = 20000  # ~1.2 % of draws take the wedge or tail paths: a few hundred of each kind
    for seed, purpose in ((0, STREAM_TURBULENCE), (12345, STREAM_SENSOR), (-7, STREAM_TURBULENCE)):
        c = _c_normals(fmu_path, tmp_path, seed, purpose, n)
        twin = stream(seed, purpose).normals(n)
        assert c == twin, next(k for k in range(n) if c[k] != twin[k])
        assert any(abs(z) > ZIGGURAT_R for z in twin)  # the tail path ran


def test_the_ziggurat_layers_have_equal_areas() -> None:
    x, ratio = ziggurat_tables()
    f = [math.exp(-0.5 * v * v) for v in x]
    areas = [x[i] * (f[i + 1] - f[i]) for i in range(1, ZIGGURAT_LAYERS)]
    areas[-1] = x[ZIGGURAT_LAYERS - 1] * (1.0 - f[ZIGGURAT_LAYERS - 1])  # the top layer reaches the peak
    assert max(abs(a - ZIGGURAT_V) for a in areas[:-1]) < 1e-13 * ZIGGURAT_V
    # R and V are published to 13 digits: the top layer takes what the recursion carries (1.2e-9 of its area)
    assert abs(areas[-1] - ZIGGURAT_V) < 1e-8 * ZIGGURAT_V
    tail = math.sqrt(math.pi / 2) * math.erfc(ZIGGURAT_R / math.sqrt(2))  # base layer: rectangle + tail
    assert abs(ZIGGURAT_R * f[1] + tail - ZIGGURAT_V) < 1e-12
    assert all(0.0 <= r < 1.0 for r in ratio)


def test_the_draws_are_standard_normal() -> None:
    z = np.array(stream(3, STREAM_TURBULENCE).normals(200_000))
    n = len(z)
    assert abs(z.mean()) < 5 / math.sqrt(n)
    assert abs(z.var() - 1.0) < 5 * math.sqrt(2 / n)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    beyond = np.mean(np.abs(z) > ZIGGURAT_R)  # the tail algorithm's share
    expected = math.erfc(ZIGGURAT_R / math.sqrt(2))
    assert abs(beyond - expected) < 5 * math.sqrt(expected / n)
    assert abs(stats.kurtosis(z)) < 5 * math.sqrt(24 / n)
