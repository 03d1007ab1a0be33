"""Shared test fixtures, and the order in which the test modules are handed out."""

import pytest

#: Modules that take most of the suite's time, heaviest first, from ``--durations`` of the
#: serial suite at 6108bc1 (set-up + calls: SENT 800 s, the case physics 440 s, checkpoints
#: 200 s, Stefan 100 s, the cases' outputs 60 s, of 1,950 s). pytest-xdist (``-n auto
#: --dist loadfile`` in pyproject.toml) hands out whole modules in collection order, so the
#: longest go first and the short ones fill in behind them: the workers finish together.
HEAVIEST_MODULES_FIRST = ("test_validation_sent.py", "test_case_physics.py",
                          "test_checkpoint.py", "test_validation_stefan.py", "test_cases.py")


def pytest_collection_modifyitems(config, items):
    """Heaviest modules first (``HEAVIEST_MODULES_FIRST``), the rest in their usual order."""
    rank = {name: i for i, name in enumerate(HEAVIEST_MODULES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable sort


@pytest.fixture
def no_assembly(monkeypatch):
    """Building a FieldStore (spaces) or a Block (forms) fails loudly: input checks must
    come before any finite-element assembly."""

    def forbidden(*args, **kwargs):
        raise AssertionError("finite-element assembly started before the input was checked")

    monkeypatch.setattr("ngcryo.store.FieldStore.__init__", forbidden)
    monkeypatch.setattr("ngcryo.solvers.block.Block.__init__", forbidden)
