"""The report as self-contained HTML: one folder, relative links, no network, no libraries.

``index.html`` holds the dataset page (summary, table of checks, findings, calibration,
augmentation, the list of episodes); the episodes themselves are on pages of
:data:`EPISODES_PER_PAGE` (``pages/episodes-NNN.html``) whose images load lazily and whose
audio players load nothing until played, so a report of hundreds of episodes opens at
once. Every value that comes from data is escaped (:func:`esc`); pages are built from
:class:`string.Template` skeletons.

Each page carries a small inline script that records failed resources and script errors
in ``data-errors`` on ``<html>`` and, once the page has loaded, whether every image
decoded in ``data-images-loaded`` (``"ok"`` or ``"failed"``). Open a page with
``?check-images`` to load lazy images eagerly first: that is how the tests check a
report in headless Chromium.
"""

from __future__ import annotations

import html
from collections.abc import Iterable, Sequence
from pathlib import Path
from string import Template
from typing import Any
from urllib.parse import quote

from maniwav_data.config.report import EPISODES_PER_PAGE
from maniwav_data.store.atomic import write_bytes_atomic

from . import words
from .figures import SPECTROGRAM_PX

CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0;color:#1d1d1f;background:#fafafa}
header{background:#20232a;color:#fff;padding:14px 24px}header h1{margin:0;font-size:20px}
header p{margin:4px 0 0;color:#c8c8c8}main{padding:12px 24px 40px;max-width:1400px}
h2{font-size:17px;margin:26px 0 8px;border-bottom:1px solid #ddd;padding-bottom:4px}
table{border-collapse:collapse;background:#fff;margin:6px 0}th,td{border:1px solid #e0e0e0;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f0f0f3}td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
.sev{font-weight:600;border-radius:3px;padding:0 6px}.sev-error{background:#fde2e1;color:#a30d0d}
.sev-warning{background:#fff1c7;color:#7a5200}.sev-info{background:#e3eefc;color:#1d4f91}.sev-ok{background:#e3f6e5;color:#1f6b2b}
.card{background:#fff;border:1px solid #ddd;border-radius:6px;padding:10px 14px;margin:14px 0}
.card h3{margin:0 0 6px;font-size:15px}.card img{max-width:100%;height:auto;display:block}
.thumbs{overflow-x:auto}.meta{color:#555}.variants{display:flex;flex-wrap:wrap;gap:12px}
.variants figure{margin:0}.variants figcaption{font-size:12px;color:#555;max-width:480px}
nav.pages a,nav.pages span{margin-right:8px}code{background:#eef;padding:0 3px;border-radius:3px}
.problems{color:#a30d0d}
.glance{display:flex;flex-wrap:wrap;gap:8px 18px;align-items:baseline}.glance .big{font-size:22px;font-weight:600}
main img{max-width:100%;height:auto}img.spectrogram{display:block;max-width:none}
.scroll{overflow-x:auto}.checks .sev{display:inline-block;margin:1px 2px 1px 0;white-space:nowrap}
td{overflow-wrap:break-word}th{white-space:nowrap}code.key{font-size:11px;color:#666;background:none}
.episodes th{white-space:normal}.episodes .checks{min-width:11em}.episodes .checks .sev{white-space:normal}
"""

# Records resource and script errors, then (after load) whether all images decoded.
SCRIPT = """
(function(){
  var root=document.documentElement, errors=[];
  root.dataset.errors="0";
  window.addEventListener("error",function(e){
    var t=e.target, what=(t&&t!==window&&(t.src||t.href))||e.message||"error";
    errors.push(String(what)); root.dataset.errors=String(errors.length);
    root.dataset.errorList=errors.join(" | ");
  },true);
  if(location.search.indexOf("check-images")>=0){
    document.addEventListener("DOMContentLoaded",function(){
      document.querySelectorAll("img").forEach(function(i){i.loading="eager";});
    });
  }
  window.addEventListener("load",function(){
    var imgs=Array.prototype.slice.call(document.images);
    function done(){
      var bad=imgs.filter(function(i){return !(i.complete&&i.naturalWidth>0);});
      root.dataset.imagesTotal=String(imgs.length);
      root.dataset.imagesBroken=String(bad.length);
      root.dataset.imagesLoaded=bad.length?"failed":"ok";
    }
    // the load event waits for the images that were loading when it fired; an image
    // made eager after that (?check-images) or revalidated on a reload may still be
    // on its way: wait for each such image's own load or error event
    var pending = imgs.filter(function(i){return !i.complete && i.loading !== "lazy";});
    Promise.all(pending.map(function(i){
      return new Promise(function(ok){
        i.addEventListener("load", ok); i.addEventListener("error", ok);
      });
    })).then(done);
  });
})();
"""

PAGE = Template(
    """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>$title</title>
<style>$css</style>
<script>$script</script>
</head><body>
<header><h1>$title</h1><p>$subtitle</p></header>
<main>
$body
</main>
</body></html>
"""
)


def esc(value: Any) -> str:
    """Text for HTML content or a quoted attribute."""
    return html.escape("" if value is None else str(value), quote=True)


def url(path: str) -> str:
    """A relative URL from a relative POSIX path (each segment percent-encoded)."""
    return "/".join(quote(part) for part in path.split("/"))


def fmt(value: Any, digits: int = 3) -> str:
    """A number for a table cell."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def sev(severity: str) -> str:
    return f'<span class="sev sev-{esc(severity)}">{esc(severity)}</span>'


def table(
    headers: Sequence[str], rows: Iterable[Sequence[str]], numeric: Sequence[int] = ()
) -> str:
    """A table; cells are HTML (escape before passing), headers are text."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = []
    for row in rows:
        cells = "".join(
            f'<td class="num">{c}</td>' if i in numeric else f"<td>{c}</td>"
            for i, c in enumerate(row)
        )
        body.append(f"<tr>{cells}</tr>")
    thead = f"<thead><tr>{head}</tr></thead>" if any(headers) else ""
    return f"<table>{thead}<tbody>{''.join(body)}</tbody></table>"


def page(title: str, subtitle: str, body: str) -> bytes:
    return PAGE.substitute(
        title=esc(title), subtitle=esc(subtitle), css=CSS, script=SCRIPT, body=body
    ).encode("utf-8")


def page_name(number: int) -> str:
    """File name of episode page ``number`` (1-based)."""
    return f"episodes-{number:03d}.html"


# ---- dataset page -------------------------------------------------------------------------


def _counted(counts: dict[str, int], unit: str = "") -> str:
    """``{"48000": 4}`` as ``48 kHz × 4`` (``unit``: how each key reads)."""

    def key(k: str) -> str:
        if unit == "fps":
            return words.frame_rate(k)
        if unit:
            try:
                return words.quantity(float(k), unit)
            except ValueError:
                return k
        return k

    return ", ".join(f"{key(k)} × {v}" for k, v in counts.items())


def _summary(doc: dict[str, Any]) -> str:
    d = doc["dataset"]
    split = (
        "from episodes.parquet"
        if d["episodes_source"] == "episodes.parquet"
        else "no split yet: one per recording"
    )
    rows = [
        ("workspace", esc(doc["workspace"])),
        (
            "sessions",
            esc(
                ", ".join(
                    f"{s['session_id']} ({s['layout']}, {s['recordings']} rec.)"
                    for s in d["sessions"]
                )
                or "–"
            ),
        ),
        ("recordings", esc(f"{d['recordings_ok']} ok, {d['recordings_failed']} failed")),
        ("episodes", esc(f"{d['episodes']} ({split})")),
        (
            "duration",
            esc(
                f"{words.duration(3600 * d['recording_hours'])} recorded, "
                f"{words.duration(3600 * d['episode_hours'])} in episodes"
            ),
        ),
        ("audio sample rates", esc(_counted(d["sample_rates_hz"], "Hz") or "–")),
        ("audio channels", esc(_counted(d["channels"]) or "–")),
        ("video frame rates", esc(_counted(d["frame_rates"], "fps") or "–")),
        ("video resolutions", esc(_counted(d["resolutions"]) or "–")),
        ("IMU streams", esc(_counted(d["imu_streams"]) or "none")),
    ]
    return table(["", ""], ([f"<b>{esc(k)}</b>", v] for k, v in rows)) + _cameras(doc)


def _cameras(doc: dict[str, Any]) -> str:
    """Cameras by model and serial; files that name no camera are listed as what they
    are (a generated clip, an edited or converted file), not as a blank camera."""
    cams, unnamed = [], 0
    for c in doc["dataset"]["cameras"]:
        if c["model"] is None and c["serial"] is None and c["firmware"] is None:
            unnamed += c["recordings"]
            continue
        cams.append(  # a camera that records only some of its identity says which
            [
                esc(c["model"] or "model not recorded"),
                esc(c["serial"] or "serial not recorded"),
                esc(c["firmware"] or "–"),
                esc(c["recordings"]),
            ]
        )
    out = "<h2>Cameras</h2>"
    if cams:
        out += table(["camera model", "serial", "firmware", "recordings"], cams, numeric=(3,))
    if unnamed:
        ids = [
            r["recording_id"]
            for r in doc["recordings"]
            if r["status"] == "ok" and not any((r.get("camera") or {}).values())
        ]
        shown = ", ".join(ids[:12]) + (f" … (+{len(ids) - 12})" if len(ids) > 12 else "")
        out += (
            f"<p>{esc(words.quantity(unnamed, ''))} "
            f"{'recording does' if unnamed == 1 else 'recordings do'} not come from a camera "
            "(no model, serial or firmware in the file: a generated, edited or converted "
            f"clip): {esc(shown)}</p>"
        )
    if not cams and not unnamed:
        out += "<p>No recordings ingested.</p>"
    return out


def _checks(doc: dict[str, Any]) -> str:
    rows = []
    for c in doc["checks"]:
        hits = c["recordings"] + [e for e in c["episodes"]]
        shown = ", ".join(hits[:12]) + (f" … (+{len(hits) - 12})" if len(hits) > 12 else "")
        status = sev(c["severity"]) if c["fired"] else sev("ok")
        rows.append(
            [
                f'{esc(words.check_label(c["check"]))}<br><code class="key">{esc(c["check"])}</code>',
                status,
                esc(c["description"]),
                esc(_threshold(c, doc["thresholds"])).replace(" ", "&nbsp;"),  # one line
                esc(c["fired"]),
                esc(shown or "–"),
            ]
        )
    return table(
        ["check", "result", "what it looks for", "threshold", "findings", "where"],
        rows,
        numeric=(4,),
    )


def _threshold(check: dict[str, Any], thresholds: dict[str, Any]) -> str:
    """A check's threshold in its unit; a range where the check has two bounds."""
    low = words.quantity(check["threshold"], check["unit"])
    high = thresholds.get("imu_rate_max_hz") if check["check"] == "imu_rate" else None
    if high is None or check["threshold"] is None:
        return low
    return f"{words.number(check['threshold'])}–{words.quantity(high, check['unit'])}"


def _glance(doc: dict[str, Any], page_of: dict[str, str]) -> str:
    """The checks' results in one line each: counts per severity, then every check that
    fired, in words, with where."""
    counts = doc["counts"]
    checks = doc["checks"]
    # checks by the severity they fired with: an info-level finding is a note, not a
    # failure, so the line does not say "n of m passed"
    fired_as = {s: sum(1 for c in checks if c["fired"] and c["severity"] == s) for s in counts}
    quiet = sum(1 for c in checks if not c["fired"])

    def n(count: int, word: str) -> str:
        return f"{count} {word}{'' if count == 1 else 's'}"

    head = (
        f'<div class="glance"><span class="big">{n(len(checks), "check")}</span>'
        f"<span>{n(fired_as['error'], 'error')}, {n(fired_as['warning'], 'warning')}, "
        f"{n(fired_as['info'], 'note')} (info); {quiet} found nothing</span>"
        f"<span>findings: {sev('error')} {counts['error']} &nbsp; {sev('warning')} "
        f"{counts['warning']} &nbsp; {sev('info')} {counts['info']}</span></div>"
    )
    fired = sorted(
        (c for c in checks if c["fired"]),
        key=lambda c: -["info", "warning", "error"].index(c["severity"]),
    )
    items = []
    for c in fired:
        targets = c["episodes"] + c["recordings"]
        links = [
            f'<a href="{esc(page_of[t])}">{esc(t)}</a>' if t in page_of else esc(t)
            for t in targets[:6]
        ]
        more = f" … (+{len(targets) - 6})" if len(targets) > 6 else ""
        items.append(
            f"<li>{sev(c['severity'])} <b>{esc(words.check_label(c['check']))}</b>: "
            f"{esc(c['description'])}; {c['fired']} finding{'s' if c['fired'] != 1 else ''} "
            f"({', '.join(links)}{more})</li>"
        )
    body = (
        f"<ul>{''.join(items)}</ul>"
        if items
        else '<p><span class="sev sev-ok">every check passed</span></p>'
    )
    return head + body


def _findings(findings: list[dict[str, Any]], link: dict[str, str] | None = None) -> str:
    if not findings:
        return '<p><span class="sev sev-ok">no findings</span></p>'
    link = link or {}
    rows = []
    for f in sorted(
        findings,
        key=lambda f: (
            -["info", "warning", "error"].index(f["severity"]),
            f["check"],
            f["recording_id"],
        ),
    ):
        target = f["episode_id"] or f["recording_id"]
        where = esc(target)
        if target in link:
            where = f'<a href="{esc(link[target])}">{where}</a>'
        rows.append(
            [sev(f["severity"]), esc(words.check_label(f["check"])), where, esc(f["message"])]
        )
    return table(["severity", "check", "recording / episode", "message"], rows)


def _calibration(doc: dict[str, Any]) -> str:
    cal = doc.get("calibration")
    if not cal:
        return "<p>No latency calibration in this workspace (<code>calibration.json</code>); export applies an audio-video offset of 0 s until <code>maniwav calibrate-latency</code> has run.</p>"
    if cal.get("error"):
        return f'<p class="problems">calibration.json could not be read: {esc(cal["error"])}</p>'
    rows = [
        (
            "audio-video offset",
            f"{1000 * cal['audio_video_offset_s']:+.1f} ms (audio recorded later when positive; audio for frame k is read at t_k + offset)",
        ),
        ("image latency", f"{1000 * cal['image_latency_s']:.1f} ms"),
        ("audio latency", f"{1000 * cal['audio_latency_s']:.1f} ms"),
    ]
    for key, value in cal.get("extra", {}).items():
        label, unit = words.field_label(key)
        rows.append((label, words.quantity(value, unit)))
    out = table(["", ""], ([f"<b>{esc(k)}</b>", esc(v)] for k, v in rows))
    if cal.get("plot"):
        out += f'<p><img src="{esc(url(cal["plot"]))}" alt="latency calibration plot" loading="lazy" width="900"></p>'
    return out


def _augmentation(doc: dict[str, Any]) -> str:
    aug = doc.get("augmentation")
    if not aug:
        return "<p>No augmentation in this workspace (<code>augment/</code>); run <code>maniwav augment</code> to add background and robot noise.</p>"
    if aug.get("error"):
        return f'<p class="problems">augment output could not be read: {esc(aug["error"])}</p>'
    rows = []
    for key, value in aug.get("summary", {}).items():
        label, unit = words.field_label(key)
        rows.append((label, words.quantity(value, unit)))
    return table(["", ""], ([f"<b>{esc(k)}</b>", esc(v)] for k, v in rows))


def _episode_index(doc: dict[str, Any], page_of: dict[str, str]) -> str:
    """One row per episode: its small log-mel image (lazy), facts in human units, and the
    checks that fired on it or its recording."""
    on_episode: dict[str, list[dict[str, Any]]] = {}
    on_recording: dict[str, list[dict[str, Any]]] = {}
    for f in doc["findings"]:
        if f["episode_id"] is None:
            on_recording.setdefault(f["recording_id"], []).append(f)
        else:
            on_episode.setdefault(f["episode_id"], []).append(f)
    w, h = SPECTROGRAM_PX
    rows = []
    for e in doc["episodes"]:
        name = esc(e["episode_id"])
        if e["episode_id"] in page_of:
            name = f'<a href="{esc(page_of[e["episode_id"]])}">{name}</a>'
        spectrogram = (e.get("files") or {}).get("spectrogram")
        image = (
            f'<img class="spectrogram" src="{esc(url(spectrogram))}" alt="log-mel of '
            f'{esc(e["episode_id"])}" loading="lazy" width="{w}" height="{h}">'
            if spectrogram
            else "not drawn"
        )
        own = on_episode.get(e["episode_id"], [])
        if e["episode_id"] != e["recording_id"]:
            own = own + on_recording.get(e["recording_id"], [])
        rows.append(
            [
                esc(e["episode_index"]),
                name,
                image,
                esc(e["recording_id"]),
                esc(f"{e['start_s']:.2f} s"),
                esc(f"{e['duration_s']:.2f} s"),
                esc(words.percent(e["contact_share"])),
                esc(len(e["onsets_s"])),
                esc(_width_mm(e)),
                _checks_cell(own, e.get("problems") or []),
            ]
        )
    return table(
        [
            "#",
            "episode",
            "log-mel (model input, dB)",
            "recording",
            "start",
            "duration",
            "contact",
            "onsets",
            "gripper width (mm)",
            "checks",
        ],
        rows,
        numeric=(0, 4, 5, 6, 7, 8),
    )


def _checks_cell(findings: list[dict[str, Any]], problems: list[str]) -> str:
    """An episode's findings as severity badges named in words (the message on hover)."""
    if not findings and not problems:
        return '<div class="checks"><span class="sev sev-ok">ok</span></div>'
    badges = [
        f'<span class="sev sev-{esc(f["severity"])}" title="{esc(f["message"])}">'
        f"{esc(words.check_label(f['check']))}</span>"
        for f in sorted(findings, key=lambda f: -["info", "warning", "error"].index(f["severity"]))
    ]
    if problems:
        badges.append(
            f'<span class="sev sev-error" title="{esc("; ".join(problems))}">not drawn</span>'
        )
    return f'<div class="checks">{"".join(badges)}</div>'


def _width_mm(e: dict[str, Any]) -> str:
    """``min–max`` gripper width of an episode in mm, or a dash."""
    g = e.get("gripper_width")
    if not g or g.get("min_m") is None:
        return "–"
    return f"{1000 * g['min_m']:.1f}–{1000 * g['max_m']:.1f}"


def _tags(doc: dict[str, Any]) -> str:
    """The finger-tag table: detection rates and gripper per recording."""
    rows = []
    for r in doc.get("tags") or []:
        rates = ", ".join(
            f"{k}: {100 * v:.0f}%"
            for k, v in sorted(r["detection_rate"].items(), key=lambda kv: int(kv[0]))
        )
        gripper = (
            esc(r["gripper_id"]) if r["gripper_id"] is not None else esc(f"none ({r['reason']})")
        )
        rows.append(
            [
                esc(r["recording_id"]),
                esc(r["role"]),
                gripper,
                esc(f"{100 * r['finger_tag_rate']:.0f}%"),
                esc(rates or "no tags"),
                esc(f"{r['frames_without_width']} of {r['n_frames']}"),
            ]
        )
    if not rows:
        return "<p>No finger-tag detections (run <code>maniwav detect-tags</code>).</p>"
    return table(
        [
            "recording",
            "role",
            "gripper",
            "finger tags seen",
            "detection rate per tag",
            "frames without width",
        ],
        rows,
        numeric=(3,),
    )


def _pager(number: int, pages: int, on_index: bool) -> str:
    """Links to the dataset page and every episode page (``number`` 0 on the index)."""
    home = "index.html" if on_index else "../index.html"
    links = [f'<a href="{home}">dataset</a>']
    for k in range(1, pages + 1):
        href = f"pages/{page_name(k)}" if on_index else page_name(k)
        links.append(f"<span>[{k}]</span>" if k == number else f'<a href="{href}">{k}</a>')
    return f'<nav class="pages">episode pages: {" ".join(links)}</nav>'


def render_index(doc: dict[str, Any], pages: int, page_of: dict[str, str]) -> bytes:
    body = [
        "<h2>Checks at a glance</h2>",
        _glance(doc, page_of),
        "<h2>Episodes</h2>",
        _pager(0, pages, True) if pages else "<p>No episode pages (JSON only or no episodes).</p>",
        f'<div class="scroll episodes">{_episode_index(doc, page_of)}</div>',
        "<h2>Dataset</h2>",
        _summary(doc),
        "<h2>Checks</h2>",
        '<p>Thresholds are documented in <code>docs/report.md</code>; the same results are in <a href="report.json">report.json</a>.</p>',
        _checks(doc),
        "<h2>Findings</h2>",
        _findings(doc["findings"], page_of),
        "<h2>Latency calibration</h2>",
        _calibration(doc),
        "<h2>Augmentation</h2>",
        _augmentation(doc),
        "<h2>Finger tags</h2>",
        _tags(doc),
    ]
    return page("maniwav report", f"{doc['workspace']} · {doc['created_utc']}", "\n".join(body))


# ---- episode pages ------------------------------------------------------------------------


def _episode_card(e: dict[str, Any], findings: list[dict[str, Any]]) -> str:
    files = e.get("files") or {}
    up = "../"
    meta = (
        f"recording <b>{esc(e['recording_id'])}</b> · {fmt(e['start_s'], 2)}–{fmt(e['end_s'], 2)} s "
        f"({fmt(e['duration_s'], 2)} s, {e['n_frames']} frames) · contact sound in "
        f"{words.percent(e['contact_share'])} of the episode · {len(e['onsets_s'])} onset(s) · peak "
        f"{fmt(e['peak'], 3)} · RMS {fmt(e['rms_db'], 1)} dBFS"
    )
    if e.get("task"):
        meta += f" · task <i>{esc(e['task'])}</i>"
    if e.get("gripper_width") and e["gripper_width"].get("min_m") is not None:
        g = e["gripper_width"]
        meta += (
            f" · gripper width {esc(_width_mm(e))} mm ({esc(g['source'])}, "
            f"{g['frames_without_width']} frame(s) without)"
        )
    parts = [
        f'<section class="card" id="{esc(e["episode_id"])}">',
        f"<h3>{esc(e['episode_id'])}</h3>",
        f'<p class="meta">{meta}</p>',
    ]
    if findings:
        parts.append(_findings(findings))
    if files.get("figure"):
        parts.append(
            f'<img src="{esc(up + url(files["figure"]))}" alt="waveform, log-mel and IMU of {esc(e["episode_id"])}" loading="lazy" width="1000" height="560">'
        )
    if files.get("thumbnails"):
        times = ", ".join(f"{t:.2f}" for t in e.get("thumbnail_times_s", []))
        parts.append(
            f'<div class="thumbs"><img src="{esc(up + url(files["thumbnails"]))}" alt="frames of {esc(e["episode_id"])}" loading="lazy"></div>'
            f'<p class="meta">frames at {esc(times)} s</p>'
        )
    if files.get("audio"):
        parts.append(
            f'<p><audio controls preload="none" src="{esc(up + url(files["audio"]))}"></audio> '
            f'<a href="{esc(up + url(files["audio"]))}">contact audio (FLAC)</a></p>'
        )
    variants = e.get("variants") or []
    if variants:
        figs = (
            [
                f'<figure><img src="{esc(up + url(files["original"]))}" alt="original log-mel" loading="lazy" width="480" height="220"><figcaption>original</figcaption></figure>'
            ]
            if files.get("original")
            else []
        )
        for v in variants:
            figs.append(
                f'<figure><img src="{esc(up + url(v["figure"]))}" alt="log-mel of {esc(v["name"])}" loading="lazy" width="480" height="220">'
                f'<figcaption>{esc(v["name"])}: {esc(v["description"])}<br><audio controls preload="none" src="{esc(up + url(v["audio"]))}"></audio></figcaption></figure>'
            )
        parts.append(f'<h4>Augmented variants</h4><div class="variants">{"".join(figs)}</div>')
    if e.get("problems"):
        parts.append(f'<p class="problems">{esc("; ".join(e["problems"]))}</p>')
    parts.append("</section>")
    return "\n".join(parts)


def render_episode_page(
    doc: dict[str, Any], episodes: list[dict[str, Any]], number: int, pages: int
) -> bytes:
    by_target: dict[str, list[dict[str, Any]]] = {}
    for f in doc["findings"]:
        by_target.setdefault(f["episode_id"] or f["recording_id"], []).append(f)
    cards = []
    for e in episodes:
        own = by_target.get(e["episode_id"], []) + (
            by_target.get(e["recording_id"], []) if e["episode_id"] != e["recording_id"] else []
        )
        cards.append(_episode_card(e, own))
    nav = _pager(number, pages, False)
    body = "\n".join([nav, *cards, nav])
    first, last = episodes[0]["episode_index"], episodes[-1]["episode_index"]
    return page(f"episodes {first}–{last}", f"{doc['workspace']} · page {number} of {pages}", body)


def write_html(out_dir: Path, doc: dict[str, Any], per_page: int = EPISODES_PER_PAGE) -> Path:
    """Write ``index.html`` and the episode pages for ``doc`` (the report.json document).

    Returns:
        the path of ``index.html``.
    """
    drawn = [e for e in doc["episodes"] if e.get("files")]
    chunks = [drawn[i : i + per_page] for i in range(0, len(drawn), per_page)]
    page_of = {}
    for k, chunk in enumerate(chunks, start=1):
        for e in chunk:
            page_of[e["episode_id"]] = f"pages/{page_name(k)}#{quote(e['episode_id'])}"
    for k, chunk in enumerate(chunks, start=1):
        write_bytes_atomic(
            out_dir / "pages" / page_name(k), render_episode_page(doc, chunk, k, len(chunks))
        )
    index = out_dir / "index.html"
    write_bytes_atomic(index, render_index(doc, len(chunks), page_of))
    return index
