"""One picture per executed command: the frame the scene was built from, Γ's masks and indices, the
pointing ray the tracker used, the intent's targets and the checked path — an observer of the
interaction loop's events (:mod:`nvp_hri.app.events`).

Files: ``<out_dir>/<scenario>_seed<seed>_seg<k>.png`` in a scripted run, ``<out_dir>/command<k>.png``
otherwise (k counts command sequences from 0).
"""

from __future__ import annotations

from pathlib import Path


class InteractionImages:
    """Saves the picture of each command once it has been executed; ``saved``: their paths."""

    def __init__(self, out_dir: str | Path, ray_kind: str = "eye_index"):
        self.out_dir = Path(out_dir)
        self.ray_kind = ray_kind
        self.saved: list[str] = []
        self._prefix = "command"
        self._scene = self._intent = self._verdict = None
        self._segment = 0

    def __call__(self, event) -> None:
        kind, objects = event.kind, event.objects
        if kind == "run_start":
            scenario, seed = event.data.get("scenario"), event.data.get("seed")
            self._prefix = f"{scenario}_seed{seed}_seg" if scenario is not None else "command"
            self._segment, self._scene = 0, None
        elif kind == "scene":
            self._scene = (objects.get("frame"), objects.get("scene"))
            self._segment = int(event.data.get("segment", self._segment))
        elif kind == "intent":
            self._intent = (objects.get("intent_obj"), objects.get("skeleton"), objects.get("ray"))
        elif kind == "plan":
            self._verdict = objects.get("verdict")
        elif kind == "execution" and self._scene is not None and self._intent is not None:
            self._save()

    def _save(self) -> None:
        from .draw import draw_interaction

        frame, scene = self._scene
        intent, skeleton, ray = self._intent
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / f"{self._prefix}{self._segment}.png"
        draw_interaction(frame, scene, skeleton, intent, self._verdict, ray=ray, ray_kind=self.ray_kind).save(path)
        self.saved.append(str(path))
        self._intent = self._verdict = None
