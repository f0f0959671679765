#!/usr/bin/env python3
"""The targets of the frontier evaluation, met or missed, from the run folders' summary.json alone.

    python3 scripts/frontier_targets.py runs/frontier runs/frontier-100000 > docs/frontier/targets.md

Every figure is read from `summary.json` (what `tempo report` wrote from `results.jsonl`): the group
rows (SR %, calls and WAM ms per successful episode) and the frontier rows (calls per episode,
dSR@calls and calls@SR with their 95% bootstrap intervals). Groups are `overall` unless a target
names `short` or `long`. The TempoWAM settings judged are fixed in advance: `tempowam` (the default
rule), `tempowam(threshold=0.5)` as the fewer-calls setting and `tempowam(threshold=1.3)` as the
more-success setting of the knob (chosen on tuning seeds 200000..=200019, docs/ALGORITHM.md).
Call ratios are of calls per episode, every episode counted (the frontier's cost): calls per
successful episode would compare different sets of tasks wherever a scheme solves none of a
task's episodes (a group's calls per success averages the tasks with successes).
"""

import json
import sys

FEWER = "tempowam(threshold=0.5)"
MORE = "tempowam(threshold=1.3)"


def load(folder):
    with open(f"{folder}/summary.json") as f:
        return {b["backbone"]: b for b in json.load(f)}


def group(b, scheme, setting, name="overall"):
    rows = [r for r in b["groups"] if r["scheme"] == scheme and r["setting"] == setting]
    for want in (name, "short" if name == "overall" else name):
        for r in rows:
            if r["group"] == want:
                return r
    return None


def frontier(b, scheme, setting, name="overall"):
    for r in b["frontier"]:
        if r["scheme"] == scheme and r["setting"] == setting and r["group"] == name:
            return r
    return None


def stat(s, fmt):
    if not s or s["value"] is None:
        return "undefined" + (f" ({s['why']})" if s and s.get("why") else "")
    ci = s.get("ci")
    return fmt(s["value"]) + (f" [{fmt(ci[0])}, {fmt(ci[1])}]" if ci else " (no interval)")


def verdict(ok):
    return "**met**" if ok else "**missed**"


def ratio_line(b, scheme, base, setting, name, max_ratio, sr_tol):
    t, f = frontier(b, scheme, setting, name), frontier(b, base, setting, name)
    if not t or not f or not f["calls"]:
        return f"- {scheme} vs {base}, {name}, {setting}: not in this run: **missed**"
    ratio, dsr = t["calls"] / f["calls"], t["sr"] - f["sr"]
    ok = ratio <= max_ratio and abs(dsr) <= sr_tol
    return (
        f"- {scheme} vs {base}, {name}, {setting}: calls per episode {t['calls']:.2f} / {f['calls']:.2f} = "
        f"{ratio:.2f}x (target <= {max_ratio:.2f}x), SR {t['sr']:.1f} vs {f['sr']:.1f} ({dsr:+.1f}; target within "
        f"{sr_tol} point): {verdict(ok)}"
    )


def section(folder):
    runs = load(folder)
    out = [f"## `{folder}`", ""]
    names = ("planner", "planner(strength=0.87)", "fastwam", "motus")
    missing = [k for k in names if k not in runs]
    if missing:
        return "\n".join(out + [f"The run has no backbone {', '.join(missing)}: run configs/eval-frontier.toml.", ""])
    p, p87, fw, mo = (runs[k] for k in names)
    out.append("Planner at full strength (privileged), TempoWAM <= 0.80x Fixed-24's calls at SR within 1 point:")
    for s in ("clean", "randomized"):
        out.append(ratio_line(p, "tempowam", "fixed:24", s, "overall", 0.80, 1.0))
    out.append("")
    out.append("Planner at strength 0.87 (privileged; Fixed-24 about 95% clean on the short tasks):")
    for s in ("clean", "randomized"):
        out.append(ratio_line(p87, "tempowam", "fixed:24", s, "short", 0.85, 1.0))
        t, f24, f12 = (group(p87, x, s, "long") for x in ("tempowam", "fixed:24", "fixed:12"))
        if t and f24 and f12:
            ok = t["sr"] - f24["sr"] >= 3 and t["sr"] > f12["sr"]
            out.append(
                f"- tempowam, long, {s}: SR {t['sr']:.1f} against Fixed-24 {f24['sr']:.1f} ({t['sr'] - f24['sr']:+.1f}; "
                f"target >= +3) and Fixed-12 {f12['sr']:.1f} (target above): {verdict(ok)}"
            )
        out.append(ratio_line(p87, "tempowam", "fixed:10", s, "overall", 0.85, 1.0))
    out.append("")
    out.append(
        f"Learned FastWAM-style stand-in: `{FEWER}` gives calls@SR <= 0.85 with its interval below 1, "
        f"`{MORE}` gives dSR@calls >= +3 with its interval above 0, in both settings:"
    )
    for s in ("clean", "randomized"):
        r = frontier(fw, FEWER, s)
        c = r and r["calls_at_sr"]
        ok = bool(c and c["value"] is not None and c["value"] <= 0.85 and c.get("ci") and c["ci"][1] < 1)
        out.append(f"- {FEWER}, {s}: calls@SR {stat(c, lambda v: f'{v:.2f}')}: {verdict(ok)}")
        r = frontier(fw, MORE, s)
        d = r and r["dsr_at_calls"]
        ok = bool(d and d["value"] is not None and d["value"] >= 3 and d.get("ci") and d["ci"][0] > 0)
        out.append(f"- {MORE}, {s}: dSR@calls {stat(d, lambda v: f'{v:+.1f}')}: {verdict(ok)}")
        r = frontier(fw, "tempowam", s)
        if r:
            out.append(
                f"- (the default, for reference) tempowam, {s}: dSR@calls {stat(r['dsr_at_calls'], lambda v: f'{v:+.1f}')}, "
                f"calls@SR {stat(r['calls_at_sr'], lambda v: f'{v:.2f}')}"
            )
    out.append("")
    out.append("Against AAC (one call = a batch of 5 samples): less WAM time per success at equal or better SR:")
    for name, b in (("planner", p), ("fastwam", fw)):
        for s in ("clean", "randomized"):
            t, a = group(b, "tempowam", s), group(b, "aac", s)
            if not t or not a or t["model_ms"] is None or a["model_ms"] is None:
                out.append(f"- {name}, {s}: no successful episodes to compare: **missed**")
                continue
            ok = t["model_ms"] < a["model_ms"] and t["sr"] >= a["sr"]
            out.append(
                f"- {name}, {s}: WAM ms per success {t['model_ms']:.2f} vs AAC {a['model_ms']:.2f}, SR {t['sr']:.1f} vs "
                f"{a['sr']:.1f}: {verdict(ok)}"
            )
    out.append("")
    out.append(
        "Motus-style with the FastWAM-trained monitor (no retraining), `tempowam`: SR within 1 point of its "
        "Fixed-16 or better, and >= 80% of the FastWAM side's relative call reduction (calls per episode, "
        "against each backbone's baseline: Fixed-16 and Fixed-24):"
    )
    for s in ("clean", "randomized"):
        mt, mf, ft, ff = (frontier(b, x, s) for b, x in ((mo, "tempowam"), (mo, "fixed:16"), (fw, "tempowam"), (fw, "fixed:24")))
        if not all(x and x["calls"] for x in (mt, mf, ft, ff)):
            out.append(f"- {s}: no successful episodes to compare: **missed**")
            continue
        m_red, f_red = 1 - mt["calls"] / mf["calls"], 1 - ft["calls"] / ff["calls"]
        share_ok = f_red > 0 and m_red >= 0.8 * f_red
        ok = mt["sr"] - mf["sr"] >= -1 and share_ok
        out.append(
            f"- {s}: Motus SR {mt['sr']:.1f} vs Fixed-16 {mf['sr']:.1f} ({mt['sr'] - mf['sr']:+.1f}); call reduction "
            f"Motus {100 * m_red:+.1f}%, FastWAM {100 * f_red:+.1f}% (a reduction exists only where it is positive): {verdict(ok)}"
        )
    out.append("")
    return "\n".join(out)


def main():
    folders = sys.argv[1:]
    if not folders:
        sys.exit("usage: frontier_targets.py RUN_FOLDER...")
    print("# The frontier evaluation's targets\n")
    print(
        "Generated by `python3 scripts/frontier_targets.py " + " ".join(folders) + "` from the folders' "
        "`summary.json` (`./scripts/frontier.sh` runs it); the definitions are in the script's docstring.\n"
    )
    for f in folders:
        print(section(f))


if __name__ == "__main__":
    main()
