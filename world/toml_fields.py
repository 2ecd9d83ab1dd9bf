"""Reading a hand-written TOML or YAML file (a scenario, a robot config, Crazyswarm2's `crazyflies.yaml`) so
that every mistake is one line naming the file and the field: "{file}: {field}: {problem}". `read_toml` and
`read_yaml` read and parse; `Fields` checks the parsed tables, raising the caller's error type (a
`ScenarioError`)."""

from __future__ import annotations

import math
from pathlib import Path

from world.scenario import ScenarioError


def one_line(text: str) -> str:
    return " ".join(text.split())


def show(value) -> str:
    """A value as it would look in TOML, shortened, for error messages."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = repr(value)
    elif isinstance(value, dict):
        text = "a table"
    elif isinstance(value, list):
        text = "[" + ", ".join(show(v) for v in value) + "]"
    else:
        text = repr(value)
    text = one_line(text)
    return text if len(text) <= 60 else text[:57] + "..."


def _read_text(path, kind: str, error: type[ScenarioError]) -> str:
    source = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise error(f"{source}: cannot read: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{source}: not valid {kind}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def read_toml(path, error: type[ScenarioError] = ScenarioError) -> dict:
    """The parsed document of a TOML file, or `error` with one line: unreadable, not UTF-8, not TOML."""
    return parse_toml(_read_text(path, "TOML", error), str(path), error)


def read_yaml(path, error: type[ScenarioError] = ScenarioError) -> dict:
    """The parsed document of a YAML file whose top is a mapping, or `error` with one line."""
    import yaml

    source = str(path)
    try:
        doc = yaml.safe_load(_read_text(path, "YAML", error))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise error(f"{source}: not valid YAML: {one_line(getattr(exc, 'problem', None) or str(exc))}{where}") from None
    if not isinstance(doc, dict):
        raise error(f"{source}: expected a mapping at the top (robots: ...), got {show(doc)}")
    return doc


def parse_toml(text: str, source: str, error: type[ScenarioError] = ScenarioError) -> dict:
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {one_line(str(exc))}") from None


class Fields:
    """Checks on the tables of one parsed document; every failure raises `error("{source}: {where}: ...")`."""

    def __init__(self, source: str, error: type[ScenarioError] = ScenarioError) -> None:
        self.source, self.error = source, error

    def fail(self, where: str, problem: str):
        raise self.error(f"{self.source}: {where}: {one_line(problem)}")

    def keys(self, table: dict, allowed: tuple[str, ...], prefix: str) -> None:
        for key in table:
            if key not in allowed:
                self.fail(f"{prefix}.{key}" if prefix else key, "unknown field")

    def table(self, doc: dict, key: str, where: str, required: bool) -> dict | None:
        value = doc.get(key)
        if value is None:
            if required:
                self.fail(where, "required section is missing")
            return None
        if not isinstance(value, dict):
            self.fail(where, f"expected a table [{where}], got {show(value)}")
        return value

    def required(self, table: dict, key: str, where: str, why: str = ""):
        if key not in table:
            self.fail(where, f"required field is missing{why}")
        return table[key]

    def number(self, value, where: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"expected a {'positive ' if positive else ''}number, got {show(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            self.fail(where, f"expected a finite number, got {show(value)}")
        if positive and not x > 0:
            self.fail(where, f"expected a positive number, got {show(value)}")
        return x

    def integer(self, value, where: str, low: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or (low is not None and value < low):
            self.fail(where, f"expected an integer{'' if low is None else f' >= {low}'}, got {show(value)}")
        return int(value)

    def pair(self, value, where: str) -> tuple[float, float]:
        return self.vector(value, where, 2)

    def vector(self, value, where: str, n: int) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != n or any(
            isinstance(v, bool) or not isinstance(v, (int, float)) for v in value
        ):
            self.fail(where, f"expected {'a pair of numbers [x, y]' if n == 2 else f'{n} numbers [x, y, z]'}, got {show(value)}")
        return tuple(self.number(v, where) for v in value)

    def text(self, value, where: str) -> str:
        if not isinstance(value, str) or not value.strip():
            self.fail(where, f"expected a non-empty string, got {show(value)}")
        return value

    def array_of_tables(self, value, where: str) -> list:
        if value is None:
            return []
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            self.fail(where, f"expected an array of tables ([[{where}]]), got {show(value)}")
        return value
