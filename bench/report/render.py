"""The report's two renderings of one content: a static web page (Jinja2 templates; ``index.html``,
``report.css``, ``report.js`` and the figures in one folder, opened from disk) and the PDF typeset
from the same template and stylesheet by WeasyPrint (print media: A4, claims and leaderboard on
landscape pages, the evidence on its own page, figures as PNG)."""
from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Any

import jinja2

TEMPLATES = Path(__file__).with_name("templates")
ASSETS = ("report.css", "report.js")
#: libraries whose log lines would otherwise reach the user's terminal (font subsetting, CSS notes)
QUIET_LOGGERS = ("weasyprint", "fontTools", "fontTools.subset", "fontTools.ttLib")


def environment() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True,
                              undefined=jinja2.StrictUndefined, keep_trailing_newline=True)


def render_html(context: dict[str, Any], pdf: bool) -> str:
    """The report page; ``pdf``: the print variant (PNG figures, evidence unfolded, no script)."""
    return environment().get_template("report.html.j2").render(**context, pdf=pdf)


def write_site(context: dict[str, Any], site_dir: str | Path) -> Path:
    """``<site_dir>/index.html`` and its stylesheet and script; the figures are already in the folder."""
    site = Path(site_dir)
    site.mkdir(parents=True, exist_ok=True)
    for name in ASSETS:
        shutil.copyfile(TEMPLATES / name, site / name)
    index = site / "index.html"
    index.write_text(render_html(context, pdf=False), encoding="utf-8")
    return index


def write_pdf(context: dict[str, Any], site_dir: str | Path, out: str | Path) -> Path:
    """The PDF of the same content, typeset by WeasyPrint with the site's stylesheet (print media)."""
    import weasyprint

    levels = {name: logging.getLogger(name).level for name in QUIET_LOGGERS}
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(logging.ERROR)
    try:
        html = weasyprint.HTML(string=render_html(context, pdf=True), base_url=str(Path(site_dir).resolve()) + "/")
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        html.write_pdf(out)
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)
    return out
