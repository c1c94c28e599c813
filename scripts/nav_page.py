"""Write the Table III block of docs/navigation.md from the runs of scripts/nav_tables.sh.

Each finished table under RUNS (``results.md`` + ``results.json`` + episode pictures) is copied
to docs/nav/<name>/, and the block between the two markers of docs/navigation.md is replaced by
every table with the learned model against the nearest-known fill (paired, the same episodes),
the share of the Baseline-to-Oracle gap each method closes, and what made the table (commit,
model sha256, non-default settings, command, machine). Nothing outside the markers is touched.
It also writes models/eval/table3.md, the one-row-per-setting summary docs/results.md shows
(``python -m proxmap_ros.learning.cards results``, run by models/cards.sh).

    python scripts/nav_page.py [RUNS]        (default runs/nav)
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from proxmap_ros.nav.experiment import paired_gain  # noqa: E402

BEGIN = "<!-- nav_tables: begin (scripts/nav_page.py writes this block) -->"
END = "<!-- nav_tables: end -->"

#: The tables in the order the page shows them: folder, heading.
TABLES = (
    ("living", "(a) Living test rooms (20-29), episode family 0"),
    ("living_seed1", "(b) Living test rooms, a second episode family (seed 1)"),
    ("cluttered", "(c) The cluttered room"),
    ("apartment", "(d) Apartment flats (never trained on; sensor noise)"),
    ("living_low", "(e) Living test rooms with low obstacles the camera saw (living-low)"),
    ("living_low_blind", "(f) Low obstacles the camera cannot see (living-low-blind)"),
    ("living_laser", "(g) The 90 degree laser, living family 0"),
    ("living_seed1_laser", "(h) The 90 degree laser, living family 1"),
    ("cluttered_laser", "(i) The 90 degree laser, cluttered room"),
    ("apartment_laser", "(j) The 90 degree laser, apartment"),
    ("living_slow", "(k) The paper's other variants and Wei et al., living family 0"),
    ("living_seed2", "(l) Living test rooms, a third episode family (seed 2)"),
)


def per_episode(doc: dict, method: str) -> np.ndarray:
    rows = sorted((r for r in doc["results"] if r["method"] == method), key=lambda r: r["episode"])
    return np.array([r["sct"] for r in rows])


def paired(doc: dict, model: str, fill: str) -> str:
    """``model``'s paired SCT gain over ``fill`` on the same episodes, with its 95% interval."""
    g, lo, hi = paired_gain(per_episode(doc, model), per_episode(doc, fill))
    return f"{100 * g:+.1f}% [{100 * lo:+.1f}, {100 * hi:+.1f}]"


def finished(runs: Path) -> list[tuple[str, str, dict]]:
    """(folder, heading, results.json) of each finished table under ``runs``, in page order."""
    return [
        (name, heading, json.loads((runs / name / "results.json").read_text()))
        for name, heading in TABLES
        if (runs / name / "results.json").is_file()
    ]


def comparison(doc: dict) -> list[str]:
    """ProxMaP against the nearest fill, and each method's share of the Oracle's gain."""
    lines = []
    methods = doc["methods"]
    table = doc["table"]
    if "baseline" in methods and "oracle" in methods:
        base, oracle = table["baseline"]["sct"], table["oracle"]["sct"]
        shares = [
            f"{table[m]['label']} {100 * (table[m]['sct'] - base) / (oracle - base):.0f}%"
            for m in methods
            if m not in ("baseline", "oracle") and oracle > base
        ]
        lines.append("Share of the Baseline-to-Oracle gap closed: " + ", ".join(shares) + ".")
    for model, fill in (("proxmap", "nearest"), ("proxmap-laser", "baseline-laser")):
        if model in methods and fill in methods:
            lines.append(
                f"{table[model]['label']} over {table[fill]['label']}, paired: "
                f"**{paired(doc, model, fill)}**."
            )
    return lines


#: the living test rooms' episode families: pooled into one paired comparison (more episodes
#: than any one family, so it resolves the small margin between ProxMaP and the nearest fill)
LIVING_FAMILIES = ("living", "living_seed1", "living_seed2")


def pooled_living(tables: list[tuple[str, str, dict]]) -> str | None:
    """ProxMaP over the nearest fill and each one's share of the Oracle's gain, on every episode
    of the living families together (None unless at least two of them are finished)."""
    docs = [doc for name, _, doc in tables if name in LIVING_FAMILIES]
    methods = ("baseline", "proxmap", "nearest", "oracle")
    docs = [d for d in docs if all(m in d["methods"] for m in methods)]
    if len(docs) < 2:
        return None
    sct = {m: np.concatenate([per_episode(d, m) for d in docs]) for m in methods}
    g, lo, hi = paired_gain(sct["proxmap"], sct["nearest"])
    base, oracle = sct["baseline"].mean(), sct["oracle"].mean()
    share = {m: (sct[m].mean() - base) / (oracle - base) for m in ("proxmap", "nearest")}
    return (
        f"**The living families pooled** ({len(docs)} families, {sct['proxmap'].size} episodes): "
        f"ProxMaP over Nearest known cell, paired: **{100 * g:+.1f}% [{100 * lo:+.1f}, "
        f"{100 * hi:+.1f}]**; share of the Baseline-to-Oracle gap closed: ProxMaP "
        f"{100 * share['proxmap']:.0f}%, Nearest known cell {100 * share['nearest']:.0f}%."
    )


def block(
    runs: Path, tables: list[tuple[str, str, dict]], docs_nav: Path, living: str | None
) -> str:
    out = [BEGIN, ""]
    for name, heading, doc in tables:
        src = runs / name
        dst = docs_nav / name
        if dst.exists():
            shutil.rmtree(dst)
        dst.mkdir(parents=True)
        for f in src.iterdir():
            if f.suffix in (".md", ".json", ".png"):
                shutil.copy2(f, dst / f.name)
        md = (src / "results.md").read_text().splitlines()
        table_lines = [line for line in md if line.startswith("|")]
        notes = [line for line in md if line.startswith(("Wall time", "Command", "Made with"))]
        out += [f"### {heading}", "", *table_lines, "", *comparison(doc), ""]
        out += [f"{n}" for n in notes] + ["", f"Per-episode JSON: [docs/nav/{name}](nav/{name})."]
        out.append("")
    if living:
        out += [living, ""]
    out.append(END)
    return "\n".join(out)


#: the summary's columns: method, heading
SUMMARY_METHODS = (
    ("baseline", "Baseline"),
    ("proxmap", "ProxMaP"),
    ("nearest", "Nearest known cell"),
    ("three-cameras", "3-Cameras"),
    ("oracle", "Oracle"),
)


def summary(tables: list[tuple[str, str, dict]], living: str | None) -> str:
    """models/eval/table3.md: SCT per setting (gain over the Baseline), ProxMaP over the nearest
    fill (paired), collisions, and the commit each table names."""
    head = " | ".join(label for _, label in SUMMARY_METHODS)
    out = [
        "## Table III (measured): closed-loop navigation, SCT",
        "",
        "Point-goal episodes with each method in the loop (`proxmap navigate`; protocol, the "
        "defaults the training rooms chose, every table with its pictures and the analysis: "
        "[navigation.md](navigation.md)), 100 episodes per setting and 200 per living family, "
        "the same episodes for every method, today's shipped models and defaults; "
        "gain = relative SCT gain over Baseline. "
        "Written by `python scripts/nav_page.py` from `bash scripts/nav_tables.sh runs/nav all`.",
        "",
        f"| setting | {head} | ProxMaP over nearest, paired [95% CI] | collisions | made with |",
        "| --- |" + " ---: |" * (len(SUMMARY_METHODS) + 2) + " --- |",
    ]
    labels = dict(SUMMARY_METHODS)
    for _, heading, doc in tables:
        if "proxmap" not in doc["methods"]:
            continue
        table, base = doc["table"], doc["table"]["baseline"]["sct"]
        cells = []
        for m, _ in SUMMARY_METHODS:
            if m not in table:
                cells.append("-")
                continue
            sct = table[m]["sct"]
            cells.append(f"{sct:.3f}" if m == "baseline" else f"{sct:.3f} ({sct / base - 1:+.1%})")
        cells.append(paired(doc, "proxmap", "nearest") if "nearest" in doc["methods"] else "-")
        hits = [
            f"{labels.get(m, m)} {table[m]['collisions']}"
            for m in doc["methods"]
            if table[m]["collisions"]
        ] or ["0"]
        made = doc.get("made_with", {}).get("commit", "?")
        made = str(made)[:7] + (" + local changes" if "local" in str(made) else "")
        out.append(f"| {heading[4:]} | " + " | ".join(cells) + f" | {', '.join(hits)} | {made} |")
    if living:
        out += ["", living]
    return "\n".join(out) + "\n"


def main() -> int:
    runs = Path(sys.argv[1]) if len(sys.argv) > 1 else REPO / "runs" / "nav"
    page = REPO / "docs" / "navigation.md"
    text = page.read_text()
    if BEGIN not in text or END not in text:
        print(f"nav_page: {page} has no '{BEGIN}' ... '{END}' block", file=sys.stderr)
        return 2
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    tables = finished(runs)
    living = pooled_living(tables)  # one bootstrap for the page and the summary
    page.write_text(head + block(runs, tables, REPO / "docs" / "nav", living) + tail)
    print(f"wrote the Table III block of {page}")
    table3 = REPO / "models" / "eval" / "table3.md"
    table3.write_text(summary(tables, living))
    print(f"wrote {table3}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
