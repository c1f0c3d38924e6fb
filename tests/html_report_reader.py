"""Reads report.html back with the standard library's html.parser (for the report tests).

Written for the tests, independent of the report's own code: sections by id, their tables as
rows of cell texts (with each row's class), figures with their captions, links, and the tags seen.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from html.parser import HTMLParser

SUPERSCRIPT = {"⁻": "-", "⁰": "0", "¹": "1", "²": "2", "³": "3", "⁴": "4", "⁵": "5", "⁶": "6", "⁷": "7", "⁸": "8", "⁹": "9"}


@dataclass
class ParsedTable:
    header: list[str] = field(default_factory=list)
    rows: list[list[str]] = field(default_factory=list)
    row_classes: list[str] = field(default_factory=list)
    in_scroll_box: bool = False

    def column(self, name: str) -> int:
        matches = [i for i, h in enumerate(self.header) if h.startswith(name)]
        assert matches, f"no column starting {name!r} in {self.header}"
        return matches[0]


@dataclass
class ParsedSection:
    ident: str
    heading: str = ""
    tables: list[ParsedTable] = field(default_factory=list)
    text: str = ""
    figures: list[dict[str, str]] = field(default_factory=list)
    links: list[str] = field(default_factory=list)


class ReportReader(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[str] = []
        self.attrs_seen: list[tuple[str, dict[str, str]]] = []
        self.sections: dict[str, ParsedSection] = {}
        self.style = ""
        self._section: ParsedSection | None = None
        self._table: ParsedTable | None = None
        self._row: list[str] | None = None
        self._cell: list[str] | None = None
        self._in_head_row = False
        self._in_style = False
        self._in_h2 = False
        self._scroll_depth: list[bool] = []
        self._figure: dict[str, str] | None = None
        self._in_caption = False

    def handle_starttag(self, tag, attrs):
        a = {k: (v or "") for k, v in attrs}
        self.tags.append(tag)
        self.attrs_seen.append((tag, a))
        if tag == "style":
            self._in_style = True
        elif tag == "section":
            self._section = ParsedSection(a.get("id", ""))
            self.sections[self._section.ident] = self._section
        elif tag == "h2":
            self._in_h2 = True
        elif tag == "div":
            self._scroll_depth.append("scroll" in a.get("class", "").split())
        elif tag == "table":
            self._table = ParsedTable(in_scroll_box=any(self._scroll_depth))
            if self._section is not None:
                self._section.tables.append(self._table)
        elif tag == "thead":
            self._in_head_row = True
        elif tag == "tbody":
            self._in_head_row = False
        elif tag == "tr":
            self._row = []
            if self._table is not None and not self._in_head_row:
                self._table.row_classes.append(a.get("class", ""))
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "figure":
            self._figure = {"src": "", "caption": ""}
        elif tag == "img" and self._figure is not None:
            self._figure["src"] = a.get("src", "")
        elif tag == "figcaption":
            self._in_caption = True
        elif tag == "a" and self._section is not None:
            self._section.links.append(a.get("href", ""))

    def handle_endtag(self, tag):
        if tag == "style":
            self._in_style = False
        elif tag == "section":
            self._section = None
        elif tag == "h2":
            self._in_h2 = False
        elif tag == "div" and self._scroll_depth:
            self._scroll_depth.pop()
        elif tag == "table":
            self._table = None
        elif tag in ("td", "th") and self._cell is not None and self._row is not None:
            self._row.append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "tr" and self._table is not None and self._row is not None:
            if self._in_head_row:
                self._table.header = self._row
            else:
                self._table.rows.append(self._row)
            self._row = None
        elif tag == "figure" and self._figure is not None:
            if self._section is not None:
                self._section.figures.append(self._figure)
            self._figure = None
        elif tag == "figcaption":
            self._in_caption = False

    def handle_data(self, data):
        if self._in_style:
            self.style += data
        if self._cell is not None:
            self._cell.append(data)
        if self._in_h2 and self._section is not None:
            self._section.heading += data
        if self._in_caption and self._figure is not None:
            self._figure["caption"] += data
        if self._section is not None:
            self._section.text += data


def read_report(text: str) -> ReportReader:
    reader = ReportReader()
    reader.feed(text)
    reader.close()
    return reader


_UNCERTAIN = re.compile(r"^\(?(?P<v>[-−]?[\d.]+) ± (?P<h>[\d.]+)\)?(?: × 10(?P<e>[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+))?$")


def parse_uncertain(text: str) -> tuple[float, float, int]:
    """``'0.3000 ± 0.0001'`` or ``'(3.999 ± 0.007) × 10⁻³'`` → (value, half-width, decimals of the
    half-width in the written mantissa, which the value must share)."""
    m = _UNCERTAIN.match(text.strip())
    assert m, f"not a value ± interval: {text!r}"
    e = int("".join(SUPERSCRIPT[c] for c in m.group("e"))) if m.group("e") else 0
    v_text, h_text = m.group("v").replace("−", "-"), m.group("h")
    decimals_v = len(v_text.split(".")[1]) if "." in v_text else 0
    decimals_h = len(h_text.split(".")[1]) if "." in h_text else 0
    assert decimals_v == decimals_h, f"value and interval rounded differently: {text!r}"
    return float(v_text) * 10.0**e, float(h_text) * 10.0**e, decimals_h - e


def check_rounded(text: str, value: float, low: float, high: float) -> None:
    """The cell states ``value`` with the half-width of [low, high], both rounded at the half-width's
    first significant digit."""
    v, h, decimals = parse_uncertain(text)
    unit = 10.0 ** (-decimals)
    half = 0.5 * (high - low)
    # the ends are doubles: far from zero each carries its own rounding (an ulp of the larger end)
    ends_ulp = math.ulp(max(abs(low), abs(high)))
    # one significant digit: the written half-width is a single digit times the unit
    assert round(h / unit) in range(1, 10), (text, h, unit)
    assert abs(h - half) <= 0.5 * unit * (1 + 1e-9) + ends_ulp, (text, half)
    assert abs(v - value) <= 0.5 * unit * (1 + 1e-9) + 1e-15, (text, value)
    assert math.isclose(unit, 10.0 ** math.floor(math.log10(h)), rel_tol=1e-9), (text, unit)
