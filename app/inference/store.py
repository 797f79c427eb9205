"""The model store: every bundle folder under one directory, each loaded and checked on its own.

Readiness is the models' state (as in KServe's model server): the service is ready when its default
bundle has loaded and passed its checks; a bundle that fails is listed with its reason and not served.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from app.errors import GestureError, InvalidBundle, ModelNotFound, ModelNotReady, shortened
from app.inference.generator import GestureModel

log = logging.getLogger("app.store")


@dataclass
class BundleStatus:
    """One folder of the store: the loaded model, or why it is not served."""

    name: str
    folder: Path
    model: GestureModel | None = None
    error: str | None = None
    state: Literal["loading", "ready", "failed"] = "loading"

    def summary(self) -> dict[str, Any]:
        """The public description used by /v1/models and readiness."""
        out: dict[str, Any] = {"name": self.name, "state": self.state}
        if self.model is not None:
            m = self.model
            out |= {"version": m.version, "fps": m.fps, "joints": list(m.joints)}
            out["text_encoder"] = (m.manifest.get("text_encoder") or {}).get("id")
        if self.error is not None:
            out["error"] = self.error
        return out


class ModelStore:
    """Every sub-folder of the store with a manifest.json is a bundle, loaded and checked independently.

    A broken bundle never stops the others: its error is kept and shown by /v1/models and readiness.
    """

    def __init__(self, folder: Path, *, default: str | None = None, threads: int = 1) -> None:
        self.folder = Path(folder)
        self.threads = threads
        self._default = default
        self.bundles: dict[str, BundleStatus] = {}
        self.loaded = False

    def discover(self) -> None:
        """List the bundles (cheap) so readiness can say 'loading' before the slow part starts."""
        if not self.folder.is_dir():
            return
        for child in sorted(self.folder.iterdir()):
            # Hidden folders are exports still being written (exporter stages them as .NAME.*.partial).
            if not child.name.startswith(".") and (child / "manifest.json").is_file():
                self.bundles.setdefault(child.name, BundleStatus(child.name, child))

    def load(self) -> None:
        """Load every bundle (blocking: run it off the event loop)."""
        self.discover()
        escaping = self._links_out()
        for status in self.bundles.values():
            try:
                outside = [p for p in escaping if p.is_relative_to(status.folder)
                           or p.is_relative_to(self.folder / "text-encoders")]
                if outside:
                    raise InvalidBundle(
                        f"Bundle {status.name!r} has links that lead out of the model store "
                        f"({', '.join(str(p.relative_to(self.folder)) for p in outside[:5])}); copy the files in "
                        "instead of linking them.")
                status.model = GestureModel.load(status.folder, threads=self.threads)
                status.state = "ready"
            except GestureError as exc:
                status.error, status.state = exc.detail, "failed"
            except Exception as exc:  # a bundle must never take the service down; keep the reason
                status.error, status.state = f"{type(exc).__name__}: {exc}", "failed"
            if status.error:
                log.warning("bundle not served", extra={"bundle": status.name, "error": status.error})
            else:
                log.info("bundle loaded", extra={"bundle": status.name, "version": status.model.version})
        if not self.bundles:  # the open endpoints say so without the path; the log says where it looked
            found = "no such folder" if not self.folder.exists() else "not a folder" if not self.folder.is_dir() else None
            log.warning("no bundle in the model store", extra={"model_store": str(self.folder.resolve()),
                                                                **({"problem": found} if found else {}),
                                                                "hint": "set GESTURE_MODEL_STORE or --model-store"})
        self.loaded = True

    def _links_out(self) -> list[Path]:
        """Symbolic links anywhere in the store whose target is outside it: never followed, never served."""
        root = self.folder.resolve()
        found = []
        for path in self.folder.rglob("*"):
            if path.is_symlink() and not path.resolve().is_relative_to(root):
                found.append(path)
        for child in self.folder.iterdir() if self.folder.is_dir() else []:
            if child.is_symlink() and child not in found and not child.resolve().is_relative_to(root):
                found.append(child)  # rglob does not descend into a linked folder, but the link itself counts
        return found

    @property
    def retryable(self) -> bool:
        """Not ready *yet* (still loading), as opposed to not ready until someone fixes the bundle."""
        status = self.bundles.get(self.default or "")
        return not self.loaded or (status is not None and status.state == "loading")

    @property
    def default(self) -> str | None:
        """The configured default, else the first bundle that loaded (by folder name)."""
        if self._default is not None:
            return self._default
        ready = [name for name, s in self.bundles.items() if s.state == "ready"]
        return ready[0] if ready else next(iter(self.bundles), None)

    def readiness(self) -> tuple[bool, str]:
        """(ready, why): ready when the default bundle is loaded."""
        if not self.loaded:
            return False, "Model bundles are still loading."
        name = self.default
        # Said on an open endpoint: no paths and no library error text (those are in the log and /v1/models).
        if name is None:
            return False, "No bundle (a folder with manifest.json) was found in the model store (GESTURE_MODEL_STORE)."
        status = self.bundles.get(name)
        if status is None:
            return False, (f"GESTURE_DEFAULT_MODEL is {shortened(name)!r}, which is not in the model store; set it "
                           f"to one of: {', '.join(self.bundles)}.")
        if status.state != "ready":
            return False, (f"The default model {name!r} failed its checks; the reason is in the service log and "
                           "in GET /v1/models.")
        return True, f"Serving {name} {status.model.version if status.model else ''}".strip()

    def get(self, name: str | None) -> GestureModel:
        """The model a request asked for (None = default), or the error that says why it cannot run."""
        if name is None and (self.default is None or self.default not in self.bundles):
            # Nothing the client sent is wrong: the deployment has no default model to run.
            raise ModelNotReady(self.readiness()[1], retry_after=1 if self.retryable else None)
        name = name or self.default
        status = self.bundles.get(name or "")
        if status is None:
            known = ", ".join(self.bundles) or "none"
            raise ModelNotFound(f"There is no model {shortened(name)!r}; available: {known}. See GET /v1/models.")
        if status.model is None:
            if status.state == "loading":
                raise ModelNotReady(f"Model {name!r} is still loading; retry in a moment.")
            raise ModelNotReady(f"Model {name!r} failed its checks and is not served until the bundle is fixed or "
                                f"re-exported: {status.error}", model=name, retry_after=None)
        return status.model
