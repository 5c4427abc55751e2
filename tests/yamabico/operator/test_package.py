"""The package re-exports every public name of its modules, as the old single module had."""

from __future__ import annotations

import importlib

import yamabico.operator

MODULES = ("messages", "codec", "status", "intake", "link")


def test_every_public_name_of_the_modules_is_the_packages() -> None:
    names: set[str] = set()
    for name in MODULES:
        module = importlib.import_module(f"yamabico.operator.{name}")
        for public in module.__all__:
            assert getattr(yamabico.operator, public) is getattr(module, public), public
        names |= set(module.__all__)
    assert set(yamabico.operator.__all__) == names
    # What the tools and the daemon import from the package.
    for public in ("OperatorLink", "LinkCodec", "load_key", "OperatorKeyError", "status_of",
                   "RobotStatus", "Request", "KEY_ENV", "MAX_PAYLOAD", "DaemonLike"):
        assert public in names
