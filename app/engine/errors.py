"""Errors the engine raises for input it cannot accept; the API turns them into 4xx answers."""

from __future__ import annotations

from collections.abc import Sequence

Loc = tuple[str | int, ...]


class InputError(ValueError):
    """Bad input, with the location of every offending field (FastAPI's ``loc`` style)."""

    def __init__(self, errors: Sequence[tuple[Loc, str]]) -> None:
        self.errors = [(tuple(loc), msg) for loc, msg in errors]
        super().__init__("; ".join(f"{'.'.join(str(p) for p in loc)}: {msg}" for loc, msg in self.errors))

    def __reduce__(self) -> tuple[type[InputError], tuple[list[tuple[Loc, str]]]]:
        # rebuilt from its errors when it crosses a process boundary (a decision worker's step)
        return (type(self), (self.errors,))

    @classmethod
    def at(cls, loc: Loc, msg: str) -> InputError:
        return cls([(loc, msg)])


class EpochConflict(Exception):
    """An epoch that contradicts what the warehouse already answered (409)."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


class FleetConflict(Exception):
    """A fleet change that cannot be made now (409): the worker carries orders, or is the last one."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


class NotFound(LookupError):
    """Something the request names does not exist (404)."""


class UnknownWarehouse(NotFound):
    """No warehouse with this id (404)."""

    def __init__(self, warehouse_id: str) -> None:
        self.warehouse_id = warehouse_id
        super().__init__(f"unknown warehouse {warehouse_id!r}")


class WarehouseExists(Exception):
    """A warehouse with this id already exists (409)."""

    def __init__(self, warehouse_id: str) -> None:
        self.warehouse_id = warehouse_id
        super().__init__(f"warehouse {warehouse_id!r} already exists")
