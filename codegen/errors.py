"""The generator's bad-input error, in a module of its own so that every validating module
(config, stm32_map) can raise it without importing the others."""

from __future__ import annotations


class ConfigError(ValueError):
    """A bad input: names the field, the value it had and the limit it broke."""

    def __init__(self, field_name: str, value: object, limit: str, source: str = "") -> None:
        self.field = field_name
        self.value = value
        self.limit = limit
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field_name} = {value!r}: {limit}")
