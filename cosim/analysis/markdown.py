"""report.md: the thesis's tables (A.3/A.4, 6.1/6.2, fig. 6.1, overruns) and the headline position-error table
in mm, from the numbers :func:`cosim.analysis.report.write_report` put in report.json."""

from __future__ import annotations

from typing import Any

from cosim.analysis.report import NAMES, blocks, md_table, stat_rows
from cosim.master.timing import format_causes


def report_markdown(report: dict[str, Any], headline: list[list[Any]]) -> str:
    runs = report["runs"]
    labs = [r["label"] for r in runs]
    fig = report["figures"]
    md = [f"# Run report\n\nGenerated {report['generated_utc']}. Statistics and spectra use the true state after "
          f"the first {report['skip_s']:g} s (settling); solve times and overruns cover the whole run.\n"]
    md.append("## Runs\n")
    md.append(md_table(["label", "run id", "scenario", "mode", "status", "active (start → end)", "ticks analysed",
                        "rate Hz"],
                       [[r["label"], r["run_id"], r["scenario"], r["mode"], r["status"],
                         f"{r['active']} → {r['active_at_end']}", r["ticks_analysed"], r["sample_rate_hz"]]
                        for r in runs]))
    for r in runs:
        md.append(f"\n## What happened: {r['label']}\n\n```\n" + "\n".join(r["story"]) + "\n```\n")
    md.append("\n## Position error per controller while it flew (mm)\n\nThe time series, with the run's events "
              "marked, are in index.html beside this file.\n")
    md.append(md_table(["run", "controller", "axis", "median", "IQR", "RMS", "max |e|"],
                       [[*r[:3], *(round(v, 2) for v in r[3:])] for r in headline]))
    md.append("\n## Errors and thrust (tables A.3 / A.4)\n\nError = true − reference; orientation error = ZYX "
              "roll, pitch, yaw − reference yaw; angular-velocity error = body rates (reference 0); thrust = "
              "applied commanded force f and actual force γ per rotor.\n")
    stats = {r["label"]: r["stats"] for r in runs}
    keys = ("median", "mean", "iqr", "range")
    header = ["signal", "axis", *(f"{NAMES[k]} {lab}" if len(labs) > 1 else NAMES[k] for k in keys for lab in labs)]
    md.append(md_table(header, stat_rows(stats, keys)))
    md += [f"\n![{k}]({v})\n" for k, v in fig.items() if k.startswith("box_")]
    md.append("\n## Frequency analysis (tables 6.1 / 6.2)\n\nOne-sided amplitude spectrum of the mean-removed "
              "signal (a sine of amplitude A peaks at A), DC ignored; cumulative RMS ends at the signal's std.\n")
    spec = {r["label"]: r["spectra"] for r in runs}
    header = ["signal", "axis", *(f"{k} {lab}" if len(labs) > 1 else k
                                  for k in ("dominant Hz", "peak amplitude") for lab in labs)]
    md.append(md_table(header, stat_rows(spec, ("dominant_hz", "peak_amplitude"))))
    md += [f"\n![{k}]({v})\n" for k, v in fig.items() if k.startswith("fft_")]
    md.append("\n## Solve times (fig. 6.1)\n\n`applied` is the applied command's solve time (`solve_ms`), "
              "the others each controller's own proposals (`<name>__solve_ms`, shadow mode included).\n")
    rows = []
    for r in runs:
        st = r["solve_time"]
        entries = ([("applied", st["active"])] if "active" in st else []) + list(st["controllers"].items())
        rows += [[r["label"], name, s["n"], s["mean"], s["p50"], s["p90"], s["p99"], s["max"], st["deadline_ms"],
                  100 * s["above_deadline_fraction"]] for name, s in entries]
    md.append(md_table(["run", "controller", "n", "mean ms", "p50 ms", "p90 ms", "p99 ms", "max ms", "deadline ms",
                        "% > deadline"], rows))
    md.append(f"\n![solve times]({fig['solve_ms']})\n")
    md.append("\n## Overruns\n")
    md.append(md_table(["run", "overrun events", "overrun ticks", "late commands", "missed cycles", "swaps",
                        "failovers", "lost", "unresponsive", "invalid commands", "master lag"],
                       [[r["label"], o["overrun_events"], o.get("overrun_ticks"), o["late_commands"],
                         o["missed_cycles"], o["swaps"], o["failovers"], o["controller_lost"],
                         o["controller_unresponsive"], o["invalid_commands"], o["master_lag"]]
                        for r in runs for o in [r["overruns"]]]))
    rows = [[r["label"], name, t.get("proposals"), t.get("overruns"), format_causes(t.get("overrun_causes")),
             t.get("missed_cycles"), t.get("late"), t.get("invalid")]
            for r in runs for name, t in r["overruns"]["per_controller"].items()]
    if rows:
        md.append("\nPer controller (manifest `timing`; causes: docs/timing.md):\n\n")
        md.append(md_table(["run", "controller", "proposals", "overruns", "causes", "missed cycles", "late",
                            "invalid"], rows))
    return blocks(md)
