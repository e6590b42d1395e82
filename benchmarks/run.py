"""Run every benchmark (`make bench`); each writes benchmarks/results/<name>.json."""

from __future__ import annotations

from benchmarks import bus_roundtrip, fmu_tick, master, nmpc


def main() -> None:
    fmu_tick.main()
    bus_roundtrip.main()
    master.main()
    nmpc.main()


if __name__ == "__main__":
    main()
