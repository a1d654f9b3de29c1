"""The page machinery: sections, plotly figures and tables in one self-contained HTML file.

A page is opened from disk, mailed, archived: it must not need the network. plotly.js (the
copy the installed plotly package ships) is inlined once; each figure is a plain plotly.js
``{"data", "layout"}`` object embedded as JSON, its numpy arrays as base64 typed arrays
(``{"dtype", "bdata", "shape"}``, which plotly.js decodes) so a few hundred thousand points
cost bytes, not digits. No MathJax, no fonts, no map tiles: nothing the page loads comes
from anywhere but the file itself.
"""

from __future__ import annotations

import base64
import functools
import html
import json
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: A plotly.js figure: ``{"data": [trace, ...], "layout": {...}}`` (numpy arrays allowed).
FigureSpec = dict[str, Any]

#: What a section says when the data it shows is not in the files it was made from.
ABSENT = "not in this report"


@dataclass(frozen=True)
class Figure:
    """One plot of a page; ``id`` is the element id the page (and its tests) find it by."""

    id: str
    spec: FigureSpec
    height_px: int = 480


@dataclass(frozen=True)
class Section:
    """A titled part of a page: its text (HTML, already escaped) and its figures."""

    id: str
    title: str
    body: str = ""
    figures: tuple[Figure, ...] = ()


def absent(what: str, why: str = "") -> str:
    """The sentence a section shows for data the report does not have."""
    tail = f" ({why})" if why else ""
    return f'<p class="absent">{esc(what)}: {ABSENT}{esc(tail)}.</p>'


def esc(text: object) -> str:
    return html.escape(str(text), quote=True)


# ---------------------------------------------------------------------------------- tables


def fmt(value: object, digits: int = 4) -> str:
    """A cell's text: numbers to ``digits`` significant figures, lists joined, None as a dash."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float | np.floating):
        v = float(value)
        return "–" if not math.isfinite(v) else f"{v:.{digits}g}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(fmt(v, digits) for v in value) + "]"
    return str(value)


def key_value_table(rows: Iterable[tuple[str, object]], table_id: str = "") -> str:
    """A two-column table of named figures (names and values escaped)."""
    ident = f' id="{esc(table_id)}"' if table_id else ""
    body = "".join(f"<tr><th>{esc(k)}</th><td>{esc(fmt(v))}</td></tr>" for k, v in rows)
    return f'<table class="kv"{ident}>{body}</table>'


def grid_table(
    columns: Sequence[str],
    rows: Iterable[Sequence[object]],
    table_id: str = "",
    best: Sequence[int | None] | None = None,
) -> str:
    """A table with a header row; ``best[r]`` is the column index (after the label) to bold."""
    ident = f' id="{esc(table_id)}"' if table_id else ""
    head = "".join(f"<th>{esc(c)}</th>" for c in columns)
    lines = []
    for r, row in enumerate(rows):
        mark = best[r] if best is not None else None
        cells = [f"<th>{esc(fmt(row[0]))}</th>"] if row else []
        for i, v in enumerate(row[1:]):
            cls = ' class="best"' if mark == i else ""
            cells.append(f"<td{cls}>{esc(fmt(v))}</td>")
        lines.append("<tr>" + "".join(cells) + "</tr>")
    body = "".join(lines)
    return f'<table class="grid"{ident}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def records_table(records: Sequence[Mapping[str, object]], table_id: str = "") -> str:
    """A list of flat records (e.g. report.json's stretches) as a table, columns in order seen."""
    columns = list(dict.fromkeys(k for r in records for k in r))
    rows = [[i + 1, *(r.get(c) for c in columns)] for i, r in enumerate(records)]
    return grid_table(["#", *columns], rows, table_id)


# --------------------------------------------------------------------------------- figures


def typed_array(a: np.ndarray) -> dict[str, str]:
    """A numpy array as plotly.js's base64 typed array (float64 sent as float32)."""
    arr = np.asarray(a)
    if arr.dtype == np.float64:
        arr = arr.astype(np.float32)
    elif arr.dtype == np.bool_:
        arr = arr.astype(np.uint8)
    elif arr.dtype == np.int64:
        arr = arr.astype(np.int32)
    arr = np.ascontiguousarray(arr)
    spec = {"dtype": arr.dtype.str.lstrip("<|="), "bdata": base64.b64encode(arr.data).decode()}
    if arr.ndim > 1:
        spec["shape"] = ", ".join(str(n) for n in arr.shape)
    return spec


def _jsonable(obj: Any) -> Any:
    """Figure objects in JSON terms: arrays as typed arrays, non-finite numbers as null."""
    if isinstance(obj, np.ndarray):
        return typed_array(obj)
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def figure_json(spec: FigureSpec) -> str:
    """The figure as compact JSON that is safe inside a ``<script>`` element."""
    text = json.dumps(_jsonable(spec), separators=(",", ":"), allow_nan=False)
    return text.replace("</", "<\\/")


def axis(title: str, **more: Any) -> dict[str, Any]:
    """An axis with its title (name and unit) and a light grid."""
    return {"title": {"text": title}, "showgrid": True, "gridcolor": "#e5e5e5", **more}


def layout(title: str, **more: Any) -> dict[str, Any]:
    """The common layout: a title, a legend, margins that leave room for colour bars."""
    base: dict[str, Any] = {
        "title": {"text": title, "x": 0.01, "xanchor": "left"},
        "showlegend": True,
        "legend": {"orientation": "h", "y": -0.18},
        "margin": {"l": 70, "r": 30, "t": 60, "b": 60},
        "paper_bgcolor": "white",
        "plot_bgcolor": "white",
        "hovermode": "closest",
    }
    base.update(more)
    return base


def stacked(n: int, gap: float = 0.08) -> list[tuple[float, float]]:
    """Vertical domains of ``n`` subplots sharing the figure's height, the first on top."""
    h = (1.0 - gap * (n - 1)) / n
    tops = [1.0 - i * (h + gap) for i in range(n)]
    return [(max(0.0, round(top - h, 6)), round(top, 6)) for top in tops]


# ------------------------------------------------------------------------------------ page


@functools.lru_cache(maxsize=1)
def plotly_js() -> str:
    """The plotly.js bundle of the installed plotly package (inlined in every page)."""
    from plotly.offline import get_plotlyjs

    return str(get_plotlyjs()).replace("</script", "<\\/script")


_CSS = """
body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1d1d1f;
background:#f6f7f9}
header{background:#1f3b57;color:#fff;padding:18px 28px}header h1{margin:0;font-size:22px}
header p{margin:4px 0 0;opacity:.85}
nav{padding:8px 28px;background:#fff;border-bottom:1px solid #ddd;position:sticky;top:0;z-index:9}
nav a{margin-right:14px;color:#1f3b57;text-decoration:none;font-size:14px}
main{padding:8px 28px 40px;max-width:1400px}
section{background:#fff;border:1px solid #e1e4e8;border-radius:6px;padding:14px 20px;margin:16px 0}
section h2{margin:0 0 8px;font-size:18px}
.figure{width:100%}
table{border-collapse:collapse;margin:8px 0;font-size:14px}
th,td{border:1px solid #e1e4e8;padding:4px 10px;text-align:left;vertical-align:top}
thead th{background:#f0f3f6}table.kv th{background:#f8f9fb;font-weight:600}
td.best{font-weight:700;background:#eaf5ea}
.absent{color:#8a5a00;font-style:italic}pre{background:#f6f8fa;padding:10px;overflow:auto;
font-size:13px;max-height:480px}
ul.warnings li{color:#8a3b00}.note{color:#555;font-size:13px}
"""

#: Draws every figure from its JSON; a drawn figure gets ``data-drawn`` (tests wait for it).
_BOOT = """
(function () {
  var divs = document.querySelectorAll("div[data-figure]");
  var pending = divs.length;
  function done(div) {
    div.setAttribute("data-drawn", "1");
    pending -= 1;
    if (pending === 0) { document.body.setAttribute("data-ready", "1"); }
  }
  if (pending === 0) { document.body.setAttribute("data-ready", "1"); }
  divs.forEach(function (div) {
    var spec = JSON.parse(document.getElementById(div.id + "-data").textContent);
    var config = {responsive: true, displaylogo: false, showLink: false, showSendToCloud: false};
    Plotly.newPlot(div, spec.data, spec.layout, config).then(function () { done(div); });
  });
})();
"""


def _section_html(sec: Section) -> str:
    parts = [f'<section id="{esc(sec.id)}"><h2>{esc(sec.title)}</h2>', sec.body]
    for fig in sec.figures:
        parts.append(
            f'<div class="figure" id="{esc(fig.id)}" data-figure="1" '
            f'style="height:{fig.height_px}px"></div>'
            f'<script type="application/json" id="{esc(fig.id)}-data">'
            f"{figure_json(fig.spec)}</script>"
        )
    parts.append("</section>")
    return "".join(parts)


def render_page(title: str, subtitle: str, sections: Sequence[Section]) -> str:
    """The whole page: header, a contents bar, the sections, plotly.js and the boot script."""
    return "".join(page_parts(title, subtitle, sections))


def page_parts(title: str, subtitle: str, sections: Sequence[Section]) -> Iterator[str]:
    """:func:`render_page`'s text a part at a time (a section's figure data is encoded only
    when its turn comes), so a writer never holds a mine's 10 MB page whole."""
    nav = "".join(f'<a href="#{esc(s.id)}">{esc(s.title)}</a>' for s in sections)
    yield (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{esc(title)}</title><style>{_CSS}</style><script>"
    )
    yield plotly_js()
    yield (
        f"</script></head><body><header><h1>{esc(title)}</h1><p>{esc(subtitle)}</p></header>"
        f"<nav>{nav}</nav><main>"
    )
    for sec in sections:
        yield _section_html(sec)
    yield f"</main><script>{_BOOT}</script></body></html>\n"
