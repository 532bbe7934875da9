"""Times shown in the browser's own time zone.

The server does not know where a browser is, so a time goes to it as an HTML <time>
element holding the instant (ISO 8601, UTC) and, as its text until the page's script
(web_assets/console.js, put into the console's page by `console_page`) rewrites it in the
browser's local time, the UTC time marked as such: a page without the script still shows
a true time.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import viser

SCRIPT = Path(__file__).resolve().parents[1] / "web_assets" / "console.js"
# the page viser serves its client from (viser 1.1.1 builds it into its package)
VISER_PAGE = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
FORMATS = {"datetime": "%Y-%m-%d %H:%M", "date": "%Y-%m-%d", "time": "%H:%M"}


def local_time(when: datetime, kind: str = "datetime") -> str:
    """`when` (timezone-aware) as a <time> element the browser shows in its local time;
    `kind`: 'datetime', 'date' or 'time'."""
    utc = when.astimezone(UTC)
    return (f'<time datetime="{utc.isoformat(timespec="seconds")}" data-local="{kind}">'
            f"{utc.strftime(FORMATS[kind])} UTC</time>")


def console_page() -> bytes:
    """viser's client page with our script in its head (viser has no hook for one)."""
    page = VISER_PAGE.read_text(encoding="utf-8")
    head_end = page.index("</head>")  # a viser without one fails the console's start
    script = f"<script>{SCRIPT.read_text(encoding='utf-8')}</script>"
    return (page[:head_end] + script + page[head_end:]).encode("utf-8")
