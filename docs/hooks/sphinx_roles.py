"""MkDocs hook: the docstrings' Sphinx roles (``:func:`x```, ``:mod:`x```, ...) render as plain code.

The package's docstrings are written for both ``help()`` and the API pages; mkdocstrings renders them as
Markdown, where a role would show as the literal text ``:func:`` before the code span.
"""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:func|mod|class|data|attr|meth|obj|exc|const):(?=<code>)")


def on_page_content(html: str, page, config, files) -> str:
    """MkDocs ``on_page_content`` event: drop the role prefix in front of each code span."""
    return _ROLE.sub("", html)
