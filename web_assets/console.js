// exotwin console: times in the browser's own time zone.
// The server sends each time as <time datetime="…UTC…" data-local="datetime|date|time">
// with the UTC time as its text (twin/local_time.py); this rewrites the text, in place,
// as the local date and time of this browser ("2026-12-15 09:30 CST"). The text node is
// changed, not replaced, so the page's own updates of it keep working (and are rewritten
// again when they come).
(() => {
  const parts = (when, options) => Object.fromEntries(
    new Intl.DateTimeFormat("en-CA", { hourCycle: "h23", ...options })
      .formatToParts(when).map((p) => [p.type, p.value]));
  const shown = (when, kind) => {
    const p = parts(when, { year: "numeric", month: "2-digit", day: "2-digit",
                            hour: "2-digit", minute: "2-digit", timeZoneName: "short" });
    const date = `${p.year}-${p.month}-${p.day}`;
    const time = `${p.hour}:${p.minute}`;
    return kind === "date" ? date : kind === "time" ? `${time} ${p.timeZoneName}`
      : `${date} ${time} ${p.timeZoneName}`;
  };
  const localise = () => {
    for (const element of document.querySelectorAll("time[data-local]")) {
      const when = new Date(element.getAttribute("datetime"));
      if (Number.isNaN(when.getTime())) continue;
      const text = shown(when, element.dataset.local);
      const node = element.firstChild;
      if (node && node.nodeType === Node.TEXT_NODE) {
        if (node.nodeValue !== text) node.nodeValue = text;
      } else if (element.textContent !== text) {
        element.textContent = text;
      }
    }
  };
  const start = () => {
    localise();
    new MutationObserver(localise).observe(document.body,
      { childList: true, subtree: true, characterData: true });
  };
  if (document.body) start(); else document.addEventListener("DOMContentLoaded", start);
})();
