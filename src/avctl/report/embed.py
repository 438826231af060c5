"""A PNG as an HTML figure with the image inline (base64), so that a report is one file."""

from __future__ import annotations

import base64
import html
from pathlib import Path


def img_tag(path: Path) -> str:
    """``<figure>`` with the PNG at ``path`` embedded, captioned by its file name's stem."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (
        f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(path.stem)}"><figcaption>'
        f"{html.escape(path.stem)}</figcaption></figure>"
    )
