"""One self-contained HTML page of a markdown report (report.md, paper.md), converted by
Python-Markdown (tables, inline HTML such as the paper's grey cells kept); every table
sorts by a click on its header (a few lines of inline JavaScript). Images and links stay
relative to the page's folder, so the page is read beside the results it shows."""
from __future__ import annotations

import html

import markdown

STYLE = """
body{font-family:system-ui,sans-serif;max-width:80em;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:.92em}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
td:first-child,th:first-child{text-align:left}
th{background:#f3f3f3;cursor:pointer;user-select:none}
th.asc::after{content:" \\25B2"}th.desc::after{content:" \\25BC"}
img{max-width:100%;height:auto;border:1px solid #eee}
code{background:#f5f5f5;padding:0 .2em}
"""

# Click a header: sort the table's rows by that column (numbers as numbers, '-' last);
# a second click reverses the order.
SORT_JS = """
document.querySelectorAll("table").forEach(function (t) {
  t.classList.add("sortable");
  t.querySelectorAll("th").forEach(function (th, i) {
    th.addEventListener("click", function () {
      var body = t.tBodies[0], rows = Array.from(body.rows), asc = !th.classList.contains("asc");
      t.querySelectorAll("th").forEach(function (h) { h.classList.remove("asc", "desc"); });
      th.classList.add(asc ? "asc" : "desc");
      function key(r) { var s = r.cells[i] ? r.cells[i].textContent.trim() : "", v = parseFloat(s);
                        return isNaN(v) ? s : v; }
      rows.sort(function (a, b) {
        var x = key(a), y = key(b), nx = typeof x === "number", ny = typeof y === "number";
        if (nx !== ny) return nx ? -1 : 1;
        return (x < y ? -1 : x > y ? 1 : 0) * (asc ? 1 : -1);
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def markdown_page(md: str, title: str, extra_html: str = "") -> str:
    """The HTML page of markdown text `md`, titled `title`; `extra_html` (the 3D views of
    reports.viewer) follows the text."""
    body = markdown.markdown(md, extensions=["tables", "sane_lists"], output_format="html") + extra_html
    return (f"<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width\">"
            f"<link rel=\"icon\" href=\"data:,\">"  # no favicon request: a served page's console stays clean
            f"<title>{html.escape(title)}</title>"
            f"<style>{STYLE}</style></head>\n<body>\n{body}\n<script>{SORT_JS}</script>\n</body></html>\n")
