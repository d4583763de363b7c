"""Reports of ``iacli calibrate``: the calibrated YAML (with comments), report.json,
report.md with figures, and the stdout table."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

import numpy as np

from iacli import __version__
from iacli.calibration.calibrate import CalibrationResult, Quantity
from iacli.calibration.evaluate import Comparison
from iacli.config_write import dump_config, fnum
from iacli.io.atomic import atomic_open
from iacli.io.hashing import sha256_path
from iacli.reports.detect_figures import ResidualBuffer
from iacli.reports.detect_report import write_json


def short_key(key: str) -> str:
    """``uncertainty.links.arm_6_link.mass`` -> ``arm_6_link.mass``,
    ``friction.coulomb.j1`` -> ``coulomb.j1``."""
    if key.startswith("uncertainty."):
        return key.split(".", 2)[-1]
    return key.split(".", 1)[-1] if key.count(".") >= 2 else key


def _line_key(q: Quantity) -> str:
    """The YAML line a quantity's comment goes on (``...com.x`` -> ``...com``)."""
    parts = q.key.split(".")
    if parts[-2] in ("com", "inertia"):
        return ".".join(parts[:-1])
    return q.key


def _fiv(lo: float, hi: float) -> str:
    return fnum(lo) if lo == hi else f"[{fnum(lo)}, {fnum(hi)}]"


def _disp(lo: float, hi: float) -> str:
    return f"{lo:.6g}" if lo == hi else f"[{lo:.6g}, {hi:.6g}]"


def calibrated_yaml(res: CalibrationResult, out: Path, logs: list[Path]) -> str:
    """The calibrated config as YAML, with a header and per-key comments."""
    o = res.options
    n_out = len(res.outliers)
    level = ("level 2 (set membership, noise bound: "
             f"{'declared disturbance + coulomb_extra' if o.noise == 'declared' else 'fit'})"
             " then level 1 (coulomb_extra + disturbance" if o.level == 2
             else "level 1 (coulomb_extra + disturbance")
    level += " and friction)" if o.friction else ")"
    header = [
        f"Calibrated by iacli {__version__} calibrate on "
        f"{_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"from {res.declared.path}",
        f"method: {level}; {res.form} rows; margin {100 * o.margin:g} %; envelope method "
        f"{o.method}",
        "logs (free motion):",
        *[f"  {p}  sha256 {sha256_path(p)}" for p in logs],
        f"samples used: {res.used - res.excluded}; outlier samples excluded: {res.excluded}"
        + (f" in {n_out} span(s) (see report)" if n_out else ""),
        "coulomb_extra + disturbance bound what the detector sees through detection.filter",
        f"in the {res.form} form (detection.form below): keep the filter, the form and "
        + ("velocity_error" if res.form == "momentum" else "the acceleration source"),
        "when using this file, or calibrate again.",
    ]
    notes: dict[str, str] = {}
    grouped: dict[str, list[Quantity]] = {}
    for q in res.quantities:
        grouped.setdefault(_line_key(q), []).append(q)
    for key, qs in grouped.items():
        if not any(q.changed for q in qs):
            notes[key] = "calibrated: unchanged (not identified)"
            continue
        if len(qs) == 1:
            q = qs[0]
            joint = key.startswith(("disturbance", "friction.coulomb_extra"))
            tag = "" if q.identified or joint else ", not identified"
            notes[key] = f"calibrated{tag}; declared {_fiv(*q.declared)}" + (
                " (sized with coulomb_extra + disturbance as one term)" if joint else "")
        else:
            ids = [q.key.split(".")[-1] for q in qs if q.identified]
            notes[key] = ("calibrated (" + (", ".join(ids) + " identified" if ids
                                            else "not identified") + "); declared "
                          + ", ".join(f"{q.key.split('.')[-1]} {_fiv(*q.declared)}"
                                      for q in qs))
    return dump_config(res.config, out, header=header, notes=notes)


def _identifiability(res: CalibrationResult) -> dict[str, Any]:
    exc = res.excitation
    assert exc is not None
    return {"rank": exc.rank, "free_unknowns": exc.columns,
            "noise_level_Nm": dict(zip(res.declared.joints, exc.noise.tolist(), strict=True)),
            "swing_Nm": exc.swing, "excitation": exc.ratio, "largest_on_joint": exc.joint,
            "weakly_excited": exc.weakly_excited(), "weak_combinations": exc.weak,
            "singular_values_in_noise_levels": exc.singular}


def _identifiability_md(ident: dict[str, Any] | None) -> list[str]:
    """report.md's section on what the logs determine."""
    if not ident or not ident["free_unknowns"]:
        return []
    noise = ", ".join(f"{j} {v:.3g}" for j, v in ident["noise_level_Nm"].items())
    lines: list[str] = []
    lines += ["", "## What the logs determine", "",
              f"Noise level per joint (N·m; the half-width of the band a fit allows: the "
              f"declared or fitted per-sample term plus the mean slack): {noise}.", "",
              f"RMS rank {ident['rank']} of {ident['free_unknowns']} free unknowns: the "
              "parameter combinations whose effect over their declared range exceeds the "
              "band on average over the samples (robustly determined, by many samples). "
              "Others can still be narrowed by the few samples where they are large."]
    if ident["weakly_excited"]:
        lines += ["", "Weakly excited by these logs: across its whole declared interval "
                  "each moves the filtered torque by less than the band, so a fit narrows "
                  "it only where the residual happens to lie near an edge of the band (a "
                  "few samples decide it). To excite it, move that joint faster or over a "
                  "wider range:", ""]
        lines += [f"- `{k}`: at most {ident['swing_Nm'][k]:.3g} N·m "
                  f"({ident['excitation'][k]:.2f} band widths), on "
                  f"{ident['largest_on_joint'][k]}" for k in ident["weakly_excited"]]
    if ident["weak_combinations"]:
        lines += ["", "Combinations below the RMS rank (largest columns): "
                  + "; ".join(", ".join(f"`{c}`" for c in w)
                              for w in ident["weak_combinations"][:6])
                  + (" ..." if len(ident["weak_combinations"]) > 6 else "")]
    return lines


def _width_table(comps: list[Comparison], joints: tuple[str, ...]) -> dict[str, Any]:
    tot = sum(c.after.samples for c in comps)
    out: dict[str, Any] = {}
    for k, j in enumerate(joints):
        b = sum(c.before.width_mean[k] * c.before.samples for c in comps) / max(tot, 1)
        a = sum(c.after.width_mean[k] * c.after.samples for c in comps) / max(tot, 1)
        out[j] = {"before": b, "after": a, "ratio": a / b if b > 0 else None}
    return out


def report_dict(res: CalibrationResult, comps: list[Comparison], inputs: dict[str, Path],
                output: Path) -> dict[str, Any]:
    cfg = res.declared
    o = res.options
    cal = [c for c in comps if c.role == "calibration"]
    hold = [c for c in comps if c.role == "hold-out"]
    unit = "A" if cfg.detection.signal == "current" else "N·m"

    def comp(c: Comparison) -> dict[str, Any]:
        return {"log": c.path, "samples": c.after.samples,
                "events_before": len(c.before.events), "events_after": len(c.after.events),
                "events_after_detail": [e.as_dict() for e in c.after.events],
                "width_before": dict(zip(cfg.joints, c.before.width_mean, strict=True)),
                "width_after": dict(zip(cfg.joints, c.after.width_mean, strict=True))}

    l2 = res.level2
    return {
        "iacli_version": __version__,
        "command": "calibrate",
        "output": str(output),
        "options": {"level": o.level, "margin": o.margin, "friction": o.friction,
                    "form": res.form,
                    "method": o.method, "outliers": o.outliers,
                    "outlier_threshold_sigma": o.outlier_threshold, "noise": o.noise},
        "signal_unit": unit,
        "logs": [{"log": lg.path, "format": lg.result.log.format, "samples": lg.samples,
                  "read": lg.result.log.samples, "skipped": {**lg.result.log.skipped},
                  "gaps": len(lg.result.log.gaps), "segments": len(lg.segments),
                  "sample_rate_hz": lg.fs, "acceleration_source": lg.result.acceleration_source,
                  "truncated": lg.result.log.truncated, "lost": lg.result.log.lost,
                  "warnings": [*lg.result.log.warnings, *lg.result.warnings]}
                 for lg in res.data.logs],
        "samples": {"total": res.data.size + res.dropped, "used": res.used - res.excluded,
                    "excluded_outliers": res.excluded,
                    "dropped_non_finite_envelope": res.dropped,
                    "unusable": res.data.size - res.used + res.dropped},
        "outliers": [{**vars(s), "calibrated_alarm": None if res.flagged is None
                      else res.flagged[k]} for k, s in enumerate(res.outliers)],
        "residual_sigma_Nm": dict(zip(cfg.joints, res.sigma, strict=True)),
        "level2": None if l2 is None else {
            "noise": o.noise,
            "min_noise_bound_Nm": dict(zip(cfg.joints, l2.rho_min.tolist(), strict=True)),
            "noise_bound_Nm": (None if o.noise == "declared"
                               else dict(zip(cfg.joints, l2.rho.tolist(), strict=True))),
            "linear_programs": l2.lp_count, "working_rows": l2.working_rows},
        "level1": {
            "per_sample_term_needed_Nm": dict(zip(cfg.joints, res.level1.needed.tolist(),
                                                  strict=True)),
            "per_sample_term_Nm": dict(zip(cfg.joints, res.level1.total.tolist(),
                                           strict=True)),
            "tightest_mean_width_Nm": dict(zip(cfg.joints, res.level1.width.tolist(),
                                               strict=True)),
            "linear_programs": res.level1.lp_count},
        "identifiability": None if res.excitation is None else _identifiability(res),
        "quantities": [{"key": q.key, "unit": q.unit, "declared": list(q.declared),
                        "calibrated": list(q.calibrated), "identified": q.identified}
                       for q in res.quantities],
        "not_identified": [q.key for q in res.quantities
                           if not q.identified and q.declared[0] < q.declared[1]
                           and not q.key.startswith(("disturbance",
                                                     "friction.coulomb_extra"))],
        "envelope_width": {"unit": unit, "calibration_logs": _width_table(cal, cfg.joints),
                           "hold_out_logs": _width_table(hold, cfg.joints) if hold else None},
        "false_alarms": {
            "calibration_logs": {"before": sum(len(c.before.events) for c in cal),
                                 "after": sum(len(c.after.events) for c in cal)},
            "hold_out_logs": None if not hold else {
                "before": sum(len(c.before.events) for c in hold),
                "after": sum(len(c.after.events) for c in hold)}},
        "evaluation": [comp(c) for c in comps],
        "warnings": res.warnings,
        "elapsed_s": res.elapsed_s,
        "inputs": {name: {"path": str(p), "sha256": sha256_path(p)} for name, p in inputs.items()},
    }


def calibration_figure(path: Path, c: Comparison, joints: tuple[str, ...], unit: str) -> None:
    """Per joint: the residual (filtered signal minus the filtered nominal model) against
    the declared and the calibrated filtered bounds (each relative to its own config's
    nominal model), calibrated events shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(joints)
    sb = c.sink_before.series()
    sa = c.sink_after.series()
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.0 * cols, 2.3 * rows), squeeze=False,
                             sharex=True)
    for k in range(n):
        ax = axes[k // cols][k % cols]
        tb, mnb, mxb = sb[:, 0], sb[:, 1:1 + 3 * n], sb[:, 1 + 3 * n:]
        ta, mna, mxa = sa[:, 0], sa[:, 1:1 + 3 * n], sa[:, 1 + 3 * n:]
        ax.plot(tb, mnb[:, n + k], color="0.6", lw=0.6, label="declared bounds")
        ax.plot(tb, mxb[:, 2 * n + k], color="0.6", lw=0.6)
        ax.fill_between(ta, mna[:, n + k], mxa[:, 2 * n + k], color="tab:green", alpha=0.3,
                        lw=0, label="calibrated bounds")
        ax.fill_between(ta, mna[:, k], mxa[:, k], color="k", lw=0.5, label="residual")
        for e in c.after.events:
            if joints[k] in e.peaks:
                ax.axvspan(e.t_start, max(e.t_end, e.t_start + 1e-3), color="tab:red",
                           alpha=0.3)
        ax.set_title(joints[k], fontsize=9)
        ax.set_ylabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=6, loc="upper right")
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)


def width_figure(path: Path, data: dict[str, Any]) -> None:
    """Mean filtered envelope width per joint, declared against calibrated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tab = data["envelope_width"]["calibration_logs"]
    joints = list(tab)
    x = np.arange(len(joints))
    fig, ax = plt.subplots(figsize=(1.0 + 1.1 * len(joints), 2.8))
    ax.bar(x - 0.2, [tab[j]["before"] for j in joints], 0.4, color="0.6", label="declared")
    ax.bar(x + 0.2, [tab[j]["after"] for j in joints], 0.4, color="tab:green",
           label="calibrated")
    ax.set_xticks(x, joints, fontsize=7, rotation=20)
    ax.set_ylabel(f"mean width [{data['signal_unit']}]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)


def write_report(out: Path, data: dict[str, Any], comps: list[Comparison],
                 joints: tuple[str, ...]) -> None:
    """report.json, report.md and the figures in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    figs = ["width.png"]
    width_figure(out / "width.png", data)
    for i, c in enumerate(comps[:8]):
        if isinstance(c.sink_after, ResidualBuffer) and isinstance(c.sink_before,
                                                                   ResidualBuffer):
            name = f"residuals_{i + 1}_{c.role}.png"
            calibration_figure(out / name, c, joints, data["signal_unit"])
            figs.append(name)
    write_json(out / "report.json", data)
    with atomic_open(out / "report.md") as fh:
        fh.write(markdown(data, figs))


def markdown(data: dict[str, Any], figures: list[str]) -> str:
    u = data["signal_unit"]
    o = data["options"]
    fa = data["false_alarms"]
    lines = ["# iacli calibrate", "",
             f"Calibrated config: `{data['output']}` (level {o['level']}, margin "
             f"{100 * o['margin']:g} %, noise bound `{o['noise']}`, outliers "
             f"`{o['outliers']}`).", "",
             f"- samples: {data['samples']['total']} read, {data['samples']['used']} used, "
             f"{data['samples']['excluded_outliers']} excluded as outliers, "
             f"{data['samples']['unusable']} unusable",
             f"- false alarms on the calibration logs: {fa['calibration_logs']['before']} "
             f"with the declared config, {fa['calibration_logs']['after']} calibrated"]
    if fa["hold_out_logs"] is not None:
        lines.append(f"- false alarms on the held-out logs: {fa['hold_out_logs']['before']} "
                     f"declared, {fa['hold_out_logs']['after']} calibrated")
    for w in data["warnings"]:
        lines.append(f"- warning: {w}")
    if data["outliers"]:
        lines += ["", "## Outliers", "",
                  "Spans far beyond the fitted model: " + (
                      "excluded from the fit" if o["outliers"] == "exclude" else
                      "kept in level 1 (`--outliers keep`), left out of level 2")
                  + ". *Declared alarm*: the declared config's filtered envelope does not "
                  "contain the signal there. *Calibrated alarm*: the calibrated detector "
                  "raises an event there (a contact); a span without one is only excluded "
                  "from the fit.", "",
                  "| log | start [s] | end [s] | samples | joints | sigma | declared alarm "
                  "| calibrated alarm |", "|---|---|---|---|---|---|---|---|"]
        yes_no = {True: "yes", False: "no", None: "not replayed"}
        for s in data["outliers"]:
            lines.append(f"| `{s['log']}` | {s['t_start']:.3f} | {s['t_end']:.3f} | "
                         f"{s['samples']} | {', '.join(s['joints'])} | {s['score']:.0f} | "
                         f"{yes_no[s['declared_exceeded']]} | "
                         f"{yes_no[s['calibrated_alarm']]} |")
    lines += ["", f"## Envelope width per joint (filtered, mean, {u})", "",
              "| joint | declared | calibrated | ratio |" +
              (" hold-out declared | hold-out calibrated |" if data["envelope_width"]
               ["hold_out_logs"] else ""),
              "|---|---|---|---|" + ("---|---|" if data["envelope_width"]["hold_out_logs"]
                                     else "")]
    cal = data["envelope_width"]["calibration_logs"]
    hold = data["envelope_width"]["hold_out_logs"]
    for j, v in cal.items():
        row = f"| {j} | {v['before']:.4g} | {v['after']:.4g} | {v['ratio']:.3f} |"
        if hold:
            row += f" {hold[j]['before']:.4g} | {hold[j]['after']:.4g} |"
        lines.append(row)
    lines += _identifiability_md(data.get("identifiability"))
    lines += ["", "## Calibrated quantities", "",
              "| key | unit | declared | calibrated | identified |", "|---|---|---|---|---|"]
    for q in data["quantities"]:
        lines.append(f"| `{q['key']}` | {q['unit']} | {_disp(*q['declared'])} | "
                     f"{_disp(*q['calibrated'])} | {'yes' if q['identified'] else 'no'} |")
    if data["not_identified"]:
        lines += ["", "Not identified by these logs (still their declared bounds or nearly): "
                  + ", ".join(f"`{k}`" for k in data["not_identified"]) + "."]
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    lines += ["", "## Inputs", ""]
    for name, info in data["inputs"].items():
        lines.append(f"- {name}: `{info['path']}` sha256 `{info['sha256']}`")
    return "\n".join(lines) + "\n"


def summary_table(data: dict[str, Any]) -> str:
    """stdout of ``iacli calibrate``."""
    u = data["signal_unit"]
    fa = data["false_alarms"]
    lines = [f"calibrated config: {data['output']} (level {data['options']['level']}, margin "
             f"{100 * data['options']['margin']:g} %)",
             f"  samples used {data['samples']['used']} of {data['samples']['total']}, "
             f"outlier samples excluded {data['samples']['excluded_outliers']} in "
             f"{len(data['outliers'])} span(s)",
             f"  false alarms, calibration logs: {fa['calibration_logs']['before']} declared -> "
             f"{fa['calibration_logs']['after']} calibrated"]
    if fa["hold_out_logs"] is not None:
        lines.append(f"  false alarms, held-out logs:    {fa['hold_out_logs']['before']} "
                     f"declared -> {fa['hold_out_logs']['after']} calibrated")
    lines.append(f"  {'joint':<16} {'width declared':>15} {'calibrated':>11} {'ratio':>6}  "
                 f"coulomb_extra + disturbance [N·m]")
    dist = data["level1"]["per_sample_term_Nm"]
    for j, v in data["envelope_width"]["calibration_logs"].items():
        d = dist.get(j, [float("nan")] * 2)
        lines.append(f"  {j:<16} {v['before']:>11.4g} {u:<3} {v['after']:>11.4g} "
                     f"{v['ratio']:>6.3f}  [{d[0]:.4g}, {d[1]:.4g}]")
    ident = [q for q in data["quantities"] if q["identified"]
             and not q["key"].startswith(("disturbance", "friction.coulomb_extra"))]
    if ident:
        lines.append("  identified: " + ", ".join(
            f"{short_key(q['key'])} {_disp(*q['calibrated'])}" for q in ident[:12])
            + (" ..." if len(ident) > 12 else ""))
    ident_d = data.get("identifiability")
    if ident_d and ident_d["free_unknowns"]:
        lines.append(f"  excitation: RMS rank {ident_d['rank']} of "
                     f"{ident_d['free_unknowns']} unknowns, "
                     f"{len(ident_d['weakly_excited'])} weakly excited (report.md)")
    if data["not_identified"]:
        lines.append(f"  not identified ({len(data['not_identified'])}): "
                     + ", ".join(short_key(k) for k in data["not_identified"][:8])
                     + (" ..." if len(data["not_identified"]) > 8 else ""))
    return "\n".join(lines)
