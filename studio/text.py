"""Text from users (names, descriptions, labels, file names, error messages) made safe to show in the studio.

viser's markdown elements render raw HTML unsanitised (``<iframe srcdoc=...>``, ``<img onerror=...>``,
``<script>`` all run) and markdown syntax (``![x](http://...)`` fetches an image), so every user-supplied
text that goes into markdown passes through :func:`md_text` first. viser's notifications, GUI labels,
dropdown options and button texts are React text nodes: shown as typed, never parsed, so they take plain
text (escaping them would show the entities).
"""

from __future__ import annotations

import string

__all__ = ["md_text", "length_text"]

MAX_CHARS = 1000  # longer texts are cut (with an ellipsis): a 1 MB name must not fill the panel

# every ASCII punctuation character becomes a numeric character reference: CommonMark shows it as that
# character and never reads it as syntax (tags, links, images, emphasis, headings, tables, autolinks)
_TABLE = {ord(c): f"&#{ord(c)};" for c in string.punctuation}
_TABLE.update({ord("\n"): " ", ord("\r"): " ", ord("\t"): " ", 0: "\ufffd"})


def md_text(value: object, max_chars: int = MAX_CHARS) -> str:
    """``value`` as inert markdown: the page shows its characters (line breaks as spaces, at most
    ``max_chars`` of them), and nothing in it becomes HTML or markdown formatting."""
    text = str(value)
    if len(text) > max_chars:
        text = text[: max_chars - 1] + "\u2026"
    return text.translate(_TABLE)


def length_text(x: float, upto: float | None = None) -> str:
    """A length x m for people, or the span x-upto m: mm below a metre (of the larger), m above, 3 significant
    figures ("0.0475 mm", "1.34 m", "0.699-1.49 mm"; a span of one value is that value)."""
    unit, scale = ("mm", 1e-3) if abs(x if upto is None else max(x, upto)) < 1.0 else ("m", 1.0)
    text = [f"{v / scale:#.3g}".rstrip(".") for v in ((x,) if upto is None else (x, upto))]
    return f"{'-'.join(dict.fromkeys(text))} {unit}"
