"""The upload page at ``/``: a plain HTML form, and the page of its answer.

Works without JavaScript (multipart POST to ``/``, the answer is a whole page); a few
lines of inline script add a busy indicator and drag-and-drop. No external URL: the
sheet comes back inline as a ``data:`` URL, styles are inline.
"""

from __future__ import annotations

import base64
import json
from html import escape

__all__ = ["form_page", "result_page", "error_page", "PAGE_CSP", "DOCS_CSP"]

#: Inline styles and script only, images from data: URLs, nothing from elsewhere.
PAGE_CSP = ("default-src 'none'; img-src 'self' data:; style-src 'unsafe-inline'; "
            "script-src 'unsafe-inline'; form-action 'self'; base-uri 'none'; frame-ancestors 'none'")
#: For /docs and /redoc: their bundles come from this server; Redoc's bundle would still
#: fetch a logo from its vendor's CDN, which this policy stops in the browser.
DOCS_CSP = ("default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
            "script-src 'self' 'unsafe-inline' blob:; worker-src 'self' blob:; connect-src 'self'; "
            "font-src 'self' data:; base-uri 'none'; frame-ancestors 'none'")

_STYLE = """
body{font:15px/1.45 system-ui,sans-serif;margin:1.5rem auto;max-width:70rem;padding:0 1rem;color:#222}
h1{font-size:1.4rem;margin:.2rem 0 1rem} form{display:grid;grid-template-columns:max-content 1fr;gap:.5rem 1rem;
align-items:center;max-width:40rem} label{font-weight:600} .row{grid-column:1/3}
.drop{border:2px dashed #999;padding:.6rem;border-radius:.4rem} .drop.over{border-color:#06c;background:#eef5ff}
button{font-size:1rem;padding:.4rem 1.2rem} .busy{display:none;margin-left:1rem} form.sending .busy{display:inline}
.error{background:#fde8e8;border:1px solid #d33;padding:.6rem .8rem;border-radius:.3rem;margin:1rem 0}
table{border-collapse:collapse;margin:1rem 0} td,th{border:1px solid #ccc;padding:.2rem .6rem;text-align:right}
img.sheet{max-width:100%;border:1px solid #ccc} pre{background:#f6f6f6;padding:.8rem;overflow:auto;max-height:30rem}
small{color:#666}
"""

_SCRIPT = """
for (const f of document.querySelectorAll('form.upload')) {
  f.addEventListener('submit', () => { f.classList.add('sending'); f.querySelector('button').disabled = true; });
  const zone = f.querySelector('.drop'), input = f.querySelector('input[name=motion]');
  const skel = f.querySelector('input[name=skeleton]');
  zone.addEventListener('dragover', e => { e.preventDefault(); zone.classList.add('over'); });
  zone.addEventListener('dragleave', () => zone.classList.remove('over'));
  zone.addEventListener('drop', e => {
    e.preventDefault(); zone.classList.remove('over');
    for (const file of e.dataTransfer.files) {
      const t = new DataTransfer(); t.items.add(file);
      const isSkel = skel.accept.split(',').some(s => s && file.name.toLowerCase().endsWith(s));
      (isSkel ? skel : input).files = t.files;
    }
  });
}
"""


def _page(title: str, body: str) -> str:
    return (f'<!doctype html><html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f'<title>{escape(title)}</title><style>{_STYLE}</style></head><body>{body}'
            f'<script>{_SCRIPT}</script></body></html>')


def _select(name: str, choices, selected, *, blank: str | None = None) -> str:
    opts = [f'<option value="">{escape(blank)}</option>'] if blank is not None else []
    for c in choices:
        sel = " selected" if str(c) == str(selected or "") else ""
        opts.append(f'<option value="{escape(str(c))}"{sel}>{escape(str(c))}</option>')
    return f'<select id="{name}" name="{name}">{"".join(opts)}</select>'


def _form(choices: dict, values: dict, limits: str) -> str:
    v = {k: values.get(k) or "" for k in ("scene", "layout", "view", "count", "method")}
    return f"""
<form class="upload" method="post" action="" enctype="multipart/form-data">
  <label for="motion">Motion file</label>
  <div class="drop"><input id="motion" name="motion" type="file" accept="{escape(choices["motion_accept"])}" required>
    <small>{escape(choices["motion_text"])} — or drop files here</small></div>
  <label for="skeleton">Skeleton ({escape(choices["skeleton_text"])})</label>
  <div><input id="skeleton" name="skeleton" type="file" accept="{escape(choices["skeleton_accept"])}">
    <small>only for {escape(choices["skeleton_for"])}</small></div>
  <label for="scene">Scene</label>{_select("scene", choices["scene"], v["scene"] or "default")}
  <label for="layout">Layout</label>{_select("layout", choices["layout"], v["layout"], blank="(the scene's)")}
  <label for="view">View</label>
  <input id="view" name="view" value="{escape(v["view"] or "auto")}" placeholder="auto, front, side, top or AZ,EL">
  <label for="count">Keyframes</label>
  <input id="count" name="count" type="number" min="1" max="{choices["count_max"]}" value="{escape(str(v["count"]))}"
         placeholder="adaptive">
  <label for="method">Method</label>{_select("method", choices["method"], v["method"] or choices["method"][0])}
  <div class="row"><button type="submit">Make the sheet</button><span class="busy">working…</span></div>
  <div class="row"><small>{escape(limits)}</small></div>
</form>"""


def form_page(choices: dict, limits: str, values: dict | None = None, *, notice: str = "") -> str:
    """The upload form; ``notice`` (already HTML) goes above it."""
    intro = ('<p>Upload a motion-capture clip to get its logical keyframes and a contact sheet. '
             'The same service answers <code>POST /v1/summaries</code> and <code>/v1/keyframes</code>; '
             'see <a href="docs">the API docs</a>.</p>')
    return _page("kaihara-kf", f"<h1>kaihara-kf</h1>{notice}{intro}{_form(choices, values or {}, limits)}")


def error_page(choices: dict, limits: str, values: dict, error: str, detail: str, request_id: str) -> str:
    notice = (f'<div class="error" role="alert"><strong>{escape(error)}</strong>: {escape(detail)} '
              f'<small>(request {escape(request_id)})</small></div>')
    return form_page(choices, limits, values, notice=notice)


def result_page(choices: dict, limits: str, values: dict, png: bytes, body: dict, request_id: str) -> str:
    """The sheet inline, the keyframe table, the JSON, and the form again."""
    fps = float(body.get("fps") or 0) or None
    rows = "".join(
        f"<tr><td>{i + 1}</td><td>{int(k)}</td><td>{(int(k) / fps) if fps else 0:.3f}</td></tr>"
        for i, k in enumerate(body.get("keyframes", ())))
    src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
    name = escape(str(body.get("source") or body.get("clip") or "clip"))
    text = escape(json.dumps(body, indent=2))
    html = (f'<h1>kaihara-kf: {name}</h1>'
            f'<p>{len(body.get("keyframes", ()))} keyframes of {int(body.get("frames", 0))} frames '
            f'at {fps or 0:g} fps. <small>(request {escape(request_id)})</small></p>'
            f'<img class="sheet" alt="contact sheet of {name}" src="{src}">'
            f'<h2>Keyframes</h2><table id="keyframes"><thead><tr><th>#</th><th>frame</th><th>time (s)</th></tr>'
            f'</thead><tbody>{rows}</tbody></table>'
            f'<h2>JSON</h2><pre id="json">{text}</pre><h2>Another clip</h2>{_form(choices, values, limits)}')
    return _page(f"kaihara-kf: {body.get('clip', 'clip')}", html)
