"""The studio's GUI panels, one module each; every panel only calls the Session and ``structures``."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable


@dataclasses.dataclass
class Context:
    """What a panel needs: the tab's session, its client (gui, scene, notifications, downloads) and a list
    of refresh callbacks the app calls a few times a second (from one thread) to update read-outs."""

    session: Any
    client: Any
    refreshers: list[Callable[[], None]] = dataclasses.field(default_factory=list)
    #: set by the panels that own them (tests and other panels read them): the Structure panel's T_kD_1
    #: rebuild worker, the Objectives, Diagnostics and Analysis panels' controls
    tkd1_builder: Any = None
    objectives_panel: Any = None
    diagnostics_panel: Any = None
    analysis_panel: Any = None
    loads_panel: Any = None  # the Loads and start panel's controls (studio.panels.loads)
    sweep_panel: Any = None  # the Sweep folder (studio.panels.sweep), when the studio was given a sweep

    @property
    def gui(self):
        return self.client.gui
