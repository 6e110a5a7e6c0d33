"""HTML pieces of the report: numbers for people, tables, figures whose captions come from their axes."""

from __future__ import annotations

import base64
import html
import io
import math
import re

import numpy as np

_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


class Raw(str):
    """A table cell (or a whole ``<tr>``) that is already HTML."""


def plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as pyplot

    return pyplot


def fmt(x, sig: int = 3) -> str:
    """A number as a reader wants it: ``sig`` significant digits, no float noise, no ``e-05``.

    None, NaN and ±inf are "–"; integers print whole; 1.2000000000000002 prints 1.2;
    2.5e-05 prints 2.5×10⁻⁵; numbers of 10 000 and more print whole (12346)."""
    if x is None:
        return "–"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if not isinstance(x, (float, np.floating)):
        return html.escape(str(x))
    x = float(x)
    if not math.isfinite(x):
        return "–"
    if x == 0:
        return "0"
    if abs(x) >= 10 ** max(sig, 4):
        return f"{x:.0f}"
    text = f"{x:.{sig}g}"
    if "e+" in text:                    # 1.14e+03: a reader wants 1140
        return f"{float(text):.0f}"
    if "e" in text:
        mantissa, exponent = text.split("e")
        return f"{mantissa}×10{str(int(exponent)).translate(_SUPERSCRIPT)}"
    return text


def pct(rate, *, of: str = "") -> str:
    """A share 0–1 as a whole percentage (one decimal below 1 %, never a 0 % that is not 0)."""
    if rate is None or not math.isfinite(rate):
        return "–"
    p = 100.0 * rate
    text = "0" if p == 0 else (f"{p:.1f}" if p < 1 else f"{p:.0f}")
    return f"{text} %{of}"


_LONG_FLOAT = re.compile(r"-?\d+\.\d{6,}")


def round_text(text: str) -> str:
    """Float noise in a message (``got 1.2000000000000002``) rounded for a reader."""
    return _LONG_FLOAT.sub(lambda m: fmt(float(m.group()), 6), text)


def cell(c) -> str:
    return c if isinstance(c, Raw) else fmt(c)


def table(header: list[str], rows: list, cls: str = "") -> str:
    """``rows``: lists of cells (numbers, or :class:`Raw` HTML), or a :class:`Raw` ``<tr>``."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join(r if isinstance(r, Raw) else "<tr>" + "".join(f"<td>{cell(c)}</td>" for c in r) + "</tr>"
                   for r in rows)
    cls_attr = f' class="{cls}"' if cls else ""
    return f"<table{cls_attr}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt().close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def image(b64: str, caption: str, *, x: str | None = None, y: str | None = None) -> str:
    """A ``<figure>``; ``x``/``y`` (its axes' labels) travel as data attributes so a test can hold
    the caption to the axes it describes."""
    attrs = "".join(f' data-{k}="{html.escape(v)}"' for k, v in (("x", x), ("y", y)) if v)
    return (f'<figure{attrs}><img alt="{html.escape(caption)}" src="data:image/png;base64,{b64}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def plot(fig, axes, what: str) -> str:
    """The figure with the caption "<y> against <x>: <what>", read from the drawn axes, so a
    caption can never name the axes the other way round. Several axes sharing one x quantity
    join their y labels ("a and b against x")."""
    axes = list(np.atleast_1d(axes))
    ys = list(dict.fromkeys(a.get_ylabel() for a in axes))
    xs = list(dict.fromkeys(a.get_xlabel() for a in axes))
    y, x = " and ".join(ys), " and ".join(xs)
    return image(png(fig), f"{y} against {x}: {what}", x=x, y=y)
