"""``furao view``: an interactive viewer in the browser.

A local Starlette app (served by uvicorn) sends the page (plain HTML, JS and CSS shipped in
``static/``) and streams frames over a WebSocket; each control change re-runs only the stages
it invalidates (:mod:`furao.viewer.session`). Needs the ``viewer`` extra.
"""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Install the ``view`` subcommand (imports the server only when it runs)."""
    from .command import add_parser as install

    install(sub)


__all__ = ["add_parser"]
