"""Times shown in the browser's own time zone.

The server does not know where a browser is, so a time goes to it as an HTML <time>
element holding the instant (ISO 8601, UTC) and, as its text until the page's script
(web_assets/console.js) rewrites it in the browser's local time, the UTC time marked as
such: a page without the script still shows a true time.
"""

from __future__ import annotations

from datetime import UTC, datetime


def local_time(when: datetime, with_date: bool = True) -> str:
    """`when` (timezone-aware) as a <time> element the browser shows in its local time."""
    utc = when.astimezone(UTC)
    shown = utc.strftime("%Y-%m-%d %H:%M" if with_date else "%H:%M")
    kind = "datetime" if with_date else "time"
    return (f'<time datetime="{utc.isoformat(timespec="seconds")}" data-local="{kind}">'
            f"{shown} UTC</time>")
