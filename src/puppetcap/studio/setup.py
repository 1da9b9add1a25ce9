"""The first-run flow: which set-up steps are done, kept in the project folder.

Steps, in the order the page offers them (:data:`STEPS`): ``markers`` (print the marker
sheet), ``camera`` (calibrate the camera with the ChArUco board), ``puppet`` (calibrate the
puppet's bone lengths and marker placements), ``character`` (upload your own character).
Each is ``todo``, ``done`` or ``skipped``. A step is marked done by its own result (the
sheet downloaded, ``camera.yaml`` or ``rig.yaml`` saved, a character chosen) or by the
page; skipping is the page's choice. The state is ``PROJECT/setup.json`` (written
atomically), so it survives a page reload and a server restart, together with what the
steps chose: the rig file and the character in use.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from puppetcap.errors import PuppetcapError
from puppetcap.io_utils import atomic_write_text
from puppetcap.studio.errors import StudioError

#: The set-up steps, in order.
STEPS = ("markers", "camera", "puppet", "character")
#: What a step can be.
STEP_STATES = ("todo", "done", "skipped")
#: File name of the state in the project folder.
SETUP_FILE = "setup.json"


class SetupState:
    """The set-up steps' state and the project's choices, persisted in ``setup.json``.

    Parameters
    ----------
    project : Path
        The project folder.
    """

    def __init__(self, project: Path) -> None:
        self.path = project / SETUP_FILE
        self._lock = threading.Lock()
        self.steps: dict[str, str] = dict.fromkeys(STEPS, "todo")
        #: Project choices: ``rig`` (a file name in the project) and ``character`` (a name).
        self.choices: dict[str, str | None] = {"rig": None, "character": None}
        if self.path.is_file():
            self._load()

    def _load(self) -> None:
        from puppetcap.textio import read_json

        try:
            data = read_json(self.path, "the studio's set-up state (JSON)")
        except PuppetcapError:
            return  # unreadable: start the flow again rather than refuse to start
        if not isinstance(data, dict):
            return
        steps = data.get("steps")
        if isinstance(steps, dict):
            for step in STEPS:
                if steps.get(step) in STEP_STATES:
                    self.steps[step] = str(steps[step])
        choices = data.get("choices")
        if isinstance(choices, dict):
            for key in self.choices:
                value = choices.get(key)
                self.choices[key] = value if isinstance(value, str) else None

    def _save(self) -> None:
        import json

        text = json.dumps({"steps": self.steps, "choices": self.choices}, indent=2)
        atomic_write_text(self.path, text + "\n")

    def set_step(self, step: str, state: str) -> None:
        """Set ``step`` to ``state`` (``todo``, ``done`` or ``skipped``) and save.

        Raises
        ------
        StudioError
            For an unknown step or state.
        """
        if step not in STEPS:
            raise StudioError(
                f"set-up step: expected one of {', '.join(STEPS)}, got {step!r}", token=step
            )
        if state not in STEP_STATES:
            raise StudioError(
                f"set-up state: expected one of {', '.join(STEP_STATES)}, got {state!r}",
                token="state",
            )
        with self._lock:
            self.steps[step] = state
            self._save()

    def choose(self, key: str, value: str | None) -> None:
        """Record a project choice (``rig`` or ``character``) and save."""
        with self._lock:
            self.choices[key] = value
            self._save()

    def to_json(self) -> dict[str, Any]:
        """Return the ``GET /api/setup`` answer: steps in order, their states, the next one."""
        pending = [s for s in STEPS if self.steps[s] == "todo"]
        return {
            "steps": [{"name": s, "state": self.steps[s]} for s in STEPS],
            "next": pending[0] if pending else None,
            "first_run": len(pending) == len(STEPS),
            "complete": not pending,
        }
