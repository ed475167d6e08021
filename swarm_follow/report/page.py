"""The report pages: ``swarm-follow report RUN_DIR`` (:func:`make_report`: PNGs, report.html,
report.md, tracks.kml) and ``--compare`` (:func:`compare_runs`)."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure

from swarm_follow.report.data import ReportError, RunData, prepare_run
from swarm_follow.report.figures import DPI, PLOT_NAMES, PLOTTERS, plot_compare, unique_labels
from swarm_follow.report.kml import write_run_kml
from swarm_follow.report.tables import (
    format_cell,
    html_table,
    markdown_table,
    settings_table,
    summary_rows,
    turn_table,
)

_CSS = (
    "body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
    "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}"
    "th{background:#eee}img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}"
)
_TITLES = {
    "slot_error": "Slot error",
    "plan_view": "Plan view",
    "altitude": "Altitude",
    "velocity": "Commanded vs actual velocity",
    "packets": "Packets",
}


def _img_data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


@dataclass
class ReportFiles:
    """What :func:`make_report` wrote, and the figures it drew (for inspection or notebooks)."""

    directory: Path
    plots: dict[str, Path]
    """PNG per figure name (:data:`PLOT_NAMES`)."""
    html: Path
    markdown: Path
    kml: Path | None
    figures: dict[str, Figure]
    data: RunData

    def all_files(self) -> list[Path]:
        files = [*self.plots.values(), self.html, self.markdown]
        return files + ([self.kml] if self.kml is not None else [])


def make_report(
    run_dir: str | Path, out_dir: str | Path | None = None, *, kml_slots: bool = True
) -> ReportFiles:
    """Every figure as PNG, ``report.html``, ``report.md`` and ``tracks.kml`` in ``out_dir`` (default
    ``RUN_DIR/report``). Raises :class:`ReportError` for a folder that is not a run."""
    data = prepare_run(run_dir)
    out = Path(out_dir) if out_dir is not None else data.directory / "report"
    out.mkdir(parents=True, exist_ok=True)
    figures = {name: PLOTTERS[name](data) for name in PLOT_NAMES}
    plots: dict[str, Path] = {}
    for name, fig in figures.items():
        plots[name] = out / f"{name}.png"
        fig.savefig(plots[name], dpi=DPI)
    kml_path = write_run_kml(data, out / "tracks.kml", include_slots=kml_slots)

    header, rows = summary_rows(data.summary)
    settings_rows = settings_table(data.settings)
    title = f"swarm-follow run {data.directory.name}"
    mission = (
        f"mission phase {data.mission_s[0]:.1f}–{data.mission_s[1]:.1f} s"
        if data.mission_s is not None
        else "no mission phase logged"
    )
    intro = (
        f"{len(data.followers)} follower(s), {mission} (time since the master's first log row). Slot error is "
        "measured against the master's true position and heading; metrics cover the mission phase."
    )
    md = [
        f"# {title}",
        "",
        intro,
        "",
        "## Summary",
        "",
        markdown_table(header, rows) if rows else "(no metrics)\n",
    ]
    turn_header, turn_rows = turn_table(data.run.summary)
    if turn_rows:
        md += ["## Formation turns", "", markdown_table(turn_header, turn_rows)]
    if settings_rows:
        md += ["## Settings", "", markdown_table(["setting", "value"], settings_rows)]
    for name in PLOT_NAMES:
        md += [f"## {_TITLES[name]}", "", f"![{_TITLES[name]}]({plots[name].name})", ""]
    md += [f"Tracks for Google Earth: [{kml_path.name}]({kml_path.name})", ""]
    md_path = out / "report.md"
    md_path.write_text("\n".join(md), encoding="utf-8")

    body = [f"<h1>{html.escape(title)}</h1>", f"<p>{html.escape(intro)}</p>", "<h2>Summary</h2>"]
    body.append(html_table(header, rows) if rows else "<p>(no metrics)</p>")
    if turn_rows:
        body += ["<h2>Formation turns</h2>", html_table(turn_header, turn_rows)]
    if settings_rows:
        body += ["<h2>Settings</h2>", html_table(["setting", "value"], settings_rows)]
    for name in PLOT_NAMES:
        body += [
            f"<h2>{html.escape(_TITLES[name])}</h2>",
            f'<img alt="{html.escape(_TITLES[name])}" src="{_img_data_uri(plots[name])}">',
        ]
    body.append(f'<p>Tracks for Google Earth: <a href="{kml_path.name}">{kml_path.name}</a></p>')
    html_path = out / "report.html"
    html_path.write_text(
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f"<style>{_CSS}</style></head><body>{''.join(body)}</body></html>\n",
        encoding="utf-8",
    )
    return ReportFiles(
        directory=out, plots=plots, html=html_path, markdown=md_path, kml=kml_path, figures=figures, data=data
    )


@dataclass
class CompareFiles:
    """What :func:`compare_runs` wrote."""

    directory: Path
    plot: Path
    html: Path
    markdown: Path
    figure: Figure
    runs: list[RunData]


def compare_runs(run_dirs: Sequence[str | Path], out_dir: str | Path) -> CompareFiles:
    """Overlay runs' slot error (``compare_error.png``) with a table of each run's metrics
    (``compare.html``, ``compare.md``) in ``out_dir``. Raises :class:`ReportError` for a bad folder or none."""
    if not run_dirs:
        raise ReportError("compare: no run folders given")
    datas = [prepare_run(d) for d in run_dirs]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig = plot_compare(datas)
    plot = out / "compare_error.png"
    fig.savefig(plot, dpi=DPI)
    header = ["run", "follower", "RMS error m", "p95 m", "max m", "min sep. m"]
    rows = []
    for data, label in zip(datas, unique_labels(datas), strict=True):
        for name, s in data.summary.items():
            rows.append(
                [
                    label,
                    str(name),
                    format_cell(s.get("rms_error_m"), "{:.2f}"),
                    format_cell(s.get("p95_error_m"), "{:.2f}"),
                    format_cell(s.get("max_error_m"), "{:.2f}"),
                    format_cell(s.get("min_separation_m"), "{:.1f}"),
                ]
            )
    md_path = out / "compare.md"
    md_path.write_text(
        "# swarm-follow: runs compared\n\n"
        + markdown_table(header, rows)
        + f"\n![slot error]({plot.name})\n",
        encoding="utf-8",
    )
    html_path = out / "compare.html"
    html_path.write_text(
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>runs compared</title><style>{_CSS}</style>'
        f"</head><body><h1>swarm-follow: runs compared</h1>{html_table(header, rows)}"
        f'<img alt="slot error" src="{_img_data_uri(plot)}"></body></html>\n',
        encoding="utf-8",
    )
    return CompareFiles(directory=out, plot=plot, html=html_path, markdown=md_path, figure=fig, runs=datas)


def report_command(run_dir: Path, compare: list[Path] | None = None, out: Path | None = None) -> int:
    """``swarm-follow report RUN_DIR [--compare RUN ...] [--out DIR]``: print the files written; 0 on success.

    Raises :class:`ReportError` (a ValueError, one line) for a bad run folder or an unwritable output
    folder (checked before anything is drawn)."""
    from swarm_follow.runlog import check_writable_dir

    if out is not None:
        try:
            check_writable_dir(out)
        except OSError as exc:
            raise ReportError(f"--out: {exc}") from None
    files = make_report(run_dir, out)
    for path in files.all_files():
        print(path)
    if compare:
        cmp = compare_runs([run_dir, *compare], files.directory / "compare")
        for path in (cmp.plot, cmp.html, cmp.markdown):
            print(path)
    return 0
