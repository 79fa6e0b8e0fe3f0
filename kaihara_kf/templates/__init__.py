"""The HTML pages: Jinja2 templates (autoescape on) and the styles and scripts they inline.

The templates sit in this folder (``base.html``, ``gallery/``, ``service/``), the
CSS and JavaScript in ``kaihara_kf/static/``, both shipped as package data.
:func:`render` fills a template; a template pulls a static file into its page with
``inline("name.css")``, so every page is one self-contained file: the gallery opens
from disk with no server and no external URL, and a service page needs no second
request.

Every ``{{ value }}`` is HTML-escaped (text and attributes, quotes included);
``|tojson`` writes JSON that is safe inside ``<script>`` (``<``, ``>``, ``&`` and
``'`` as ``\\u`` escapes). Only the static files are inlined unescaped.

Jinja2 is imported on the first page rendered, never with this module; without it
the error says what to install.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from importlib import resources

__all__ = ["render", "inline", "fingerprint"]

#: What a page is made of, besides its data: the files whose bytes :func:`fingerprint` covers.
_PAGE_FILES = {"templates": (".html",), "static": (".css", ".js")}


def _jinja2():
    try:
        import jinja2
    except ImportError:
        from ..errors import UsageError

        raise UsageError("writing HTML pages needs Jinja2: pip install 'kaihara_kf[render]' "
                         "(or pip install jinja2)") from None
    return jinja2


@lru_cache(maxsize=1)
def _environment():
    jinja2 = _jinja2()
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("kaihara_kf", "templates"),
        autoescape=True,  # every template here is HTML
        undefined=jinja2.StrictUndefined,  # a misspelt name is an error, not an empty string
        trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True,
    )
    # Compact JSON for the gallery's embedded clip list (5,000 clips: 1.9 MB); names as written.
    env.policies["json.dumps_kwargs"] = {"ensure_ascii": False, "separators": (",", ":"), "allow_nan": False}
    env.globals["inline"] = inline
    return env


def render(template: str, **context) -> str:
    """The page ``template`` (a path in this folder, e.g. ``"gallery/index.html"``) filled with ``context``."""
    return _environment().get_template(template).render(**context)


@lru_cache(maxsize=None)
def _static_text(name: str) -> str:
    text = (resources.files("kaihara_kf") / "static" / name).read_text(encoding="utf-8")
    # Inlined raw into <style>/<script>: a closing tag inside would end the element early.
    tag = "</style" if name.endswith(".css") else "</script"
    if tag in text.lower():
        raise ValueError(f"static/{name} contains {tag}>")
    return text


def inline(name: str):
    """The text of ``static/<name>``, marked safe for the template (it is ours, not user data)."""
    from markupsafe import Markup  # installed with Jinja2; imported only once a page is rendered

    return Markup(_static_text(name))


@lru_cache(maxsize=1)
def fingerprint() -> str:
    """sha256 over every template and static file: part of each gallery page's key."""
    digest = hashlib.sha256()
    for rel, data in sorted(_page_files()):
        digest.update(rel.encode() + b"\0" + data + b"\0")
    return digest.hexdigest()


def _page_files():
    """``(path relative to the package, bytes)`` of every template and static file."""
    root = resources.files("kaihara_kf")
    for folder, suffixes in _PAGE_FILES.items():
        stack = [(folder, root / folder)]
        while stack:
            rel, node = stack.pop()
            for child in node.iterdir():
                if child.is_dir():
                    stack.append((f"{rel}/{child.name}", child))
                elif child.name.endswith(suffixes):
                    yield f"{rel}/{child.name}", child.read_bytes()
