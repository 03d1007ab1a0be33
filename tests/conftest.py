"""Shared test fixtures."""

import pytest


@pytest.fixture
def no_assembly(monkeypatch):
    """Building a FieldStore (spaces) or a Block (forms) fails loudly: input checks must
    come before any finite-element assembly."""

    def forbidden(*args, **kwargs):
        raise AssertionError("finite-element assembly started before the input was checked")

    monkeypatch.setattr("ngcryo.store.FieldStore.__init__", forbidden)
    monkeypatch.setattr("ngcryo.solvers.block.Block.__init__", forbidden)
