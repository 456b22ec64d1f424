"""JSON bodies for the validation tests (the planner's parser and the service's fuzzing):
values of every JSON type, the places in a body, and the field a refusal must name."""

from __future__ import annotations

import copy
from typing import Any

from hypothesis import strategies as st

#: Finite floats only: json.dumps would write an infinity as the non-JSON ``Infinity``.
finite = st.floats(allow_nan=False, allow_infinity=False)
json_scalars = st.none() | st.booleans() | st.integers() | finite | st.text(max_size=12)
#: Any JSON value, nested (arrays and objects of up to four members).
json_values = st.recursive(
    json_scalars,
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=8,
)
#: A value of each JSON type (arrays and objects of any values, nested).
OF_TYPE = {
    "null": st.none(),
    "boolean": st.booleans(),
    "number": st.integers() | finite,
    "string": st.text(max_size=12),
    "array": st.lists(json_values, max_size=3),
    "object": st.dictionaries(st.text(max_size=8), json_values, max_size=3),
}

Path = tuple[str | int, ...]


def places(value: Any, path: Path = ()) -> list[Path]:
    """Every place in a JSON value, the root included, as the keys and indices to it."""
    out = [path]
    if isinstance(value, dict):
        for k, v in value.items():
            out += places(v, (*path, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += places(v, (*path, i))
    return out


def field_of(path: Path) -> str:
    """The field an error must name when the value at ``path`` is wrong: a pose's vector,
    not its element (``target.position``, ``waypoints[1].rpy``, ``times[2]``); a travel
    direction as a whole; one element of a soft-limit corner (``soft_limits.max[2]``)."""
    if not path:
        return "body"
    head, rest = str(path[0]), path[1:]
    if head == "direction":
        return head
    if head == "soft_limits" and len(rest) >= 2:
        return f"{head}.{rest[0]}[{rest[1]}]"
    if head in ("waypoints", "poses", "times") and rest:
        head, rest = f"{head}[{rest[0]}]", rest[1:]
    return f"{head}.{rest[0]}" if rest else head


def get(value: Any, path: Path) -> Any:
    for k in path:
        value = value[k]
    return value


def replaced(value: Any, path: Path, new: Any) -> Any:
    """A copy of ``value`` with ``new`` at ``path``."""
    if not path:
        return new
    out = copy.deepcopy(value)
    get(out, path[:-1])[path[-1]] = new
    return out
