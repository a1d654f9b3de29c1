"""HTML pages: one self-contained ``report.html`` per map folder, suite run and plan.

Every page is a pure function of its data to HTML text (:func:`map_page_html`, and the
plan and suite pages beside it), written atomically; nothing here prints. See
:mod:`luojia_map.report.page` for how a page stays self-contained and
:mod:`luojia_map.report.scene` for how a cloud is decimated for the browser.
"""

from luojia_map.report.map_data import MapData, load_map_data
from luojia_map.report.map_page import (
    MAP_PAGE,
    map_page_html,
    map_page_parts,
    map_sections,
    write_map_page,
)
from luojia_map.report.scans import SCANS_CSV, ScanSeries, read_scans_csv

__all__ = [
    "MAP_PAGE",
    "SCANS_CSV",
    "MapData",
    "ScanSeries",
    "load_map_data",
    "map_page_html",
    "map_page_parts",
    "map_sections",
    "read_scans_csv",
    "write_map_page",
]
