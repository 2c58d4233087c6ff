"""Case dictionaries as TOML text, and overrides of their keys (the inverse of :mod:`tomllib`).

hexbem writes case files (variants of the validation report, cases edited through the API, the case
text stored in every results file) from plain dictionaries of sections. The standard library reads
TOML but does not write it; case files need only sections of scalars and arrays, arrays of tables
inside a section (``[[nonlinearity.weak_clusters]]``) and top-level arrays of tables (``[[loads]]``),
so this small writer is enough and round-trips through :func:`tomllib.loads`.

>>> import tomllib
>>> data = {"lattice": {"N": 4}, "loads": [{"particle": [0, 0], "amplitude": 1e6}]}
>>> tomllib.loads(dump_toml(data)) == data
True
"""

from __future__ import annotations

import json
import math

__all__ = ["dump_toml", "merge", "set_dotted"]


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v!r} to TOML")
        r = repr(v)
        return r if any(c in r for c in ".e") else r + ".0"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _is_tables(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dump_toml(data: dict, header: str = "") -> str:
    """TOML text of a case dictionary; ``header`` lines become comments at the top.

    >>> text = dump_toml({"lattice": {"N": 4}, "nonlinearity": {"enabled": True,
    ...                   "weak_clusters": [{"center": [-1.0, 1.7], "radius": 0.9}]}})
    >>> import tomllib; tomllib.loads(text)["nonlinearity"]["weak_clusters"][0]["radius"]
    0.9
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    for section, table in data.items():
        if _is_tables(table):
            for item in table:
                lines += ["", f"[[{section}]]"] + [f"{k} = {_value(v)}" for k, v in item.items()]
            continue
        lines += ["", f"[{section}]"]
        tables = {k: v for k, v in table.items() if _is_tables(v)}
        lines += [f"{key} = {_value(value)}" for key, value in table.items() if key not in tables]
        for key, items in tables.items():
            for item in items:
                lines += ["", f"[[{section}.{key}]]"] + [f"{k} = {_value(v)}" for k, v in item.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


def merge(base: dict, overrides: dict) -> dict:
    """``base`` with ``overrides`` ({section: {key: value}}) applied; a value None deletes the key.

    >>> merge({"time": {"end": 50.0}}, {"time": {"end": None, "output_interval": 0.5}})
    {'time': {'output_interval': 0.5}}
    """
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for section, keys in overrides.items():
        table = out.setdefault(section, {})
        for key, value in keys.items():
            if value is None:
                table.pop(key, None)
            else:
                table[key] = value
    return out


def set_dotted(data: dict, changes: dict) -> dict:
    """A copy of ``data`` with ``{"section.key": value}`` changes; ``"loads.1.amplitude"`` indexes an array
    of tables and a whole section or table may be given as a dict. Keys are checked later by the schema.

    >>> set_dotted({"load": {"amplitude": 1e6}}, {"load.amplitude": 2e6, "time.end": 30.0})
    {'load': {'amplitude': 2000000.0}, 'time': {'end': 30.0}}
    """
    import copy

    out = copy.deepcopy(data)
    for dotted, value in changes.items():
        parts = str(dotted).split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise KeyError(f"'{'.'.join(parts[:i])}' has {len(node)} entries; '{part}' is not one of "
                                   f"0..{len(node) - 1}")
                node = node[int(part)]
                continue
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            if not isinstance(nxt, (dict, list)):
                raise KeyError(f"'{'.'.join(parts[:i + 1])}' is a value, not a section")
            node = nxt
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise KeyError(f"'{'.'.join(parts[:-1])}' has {len(node)} entries; '{last}' is not one of them")
            node[int(last)] = copy.deepcopy(value)
        else:
            node[last] = copy.deepcopy(value)
    return out
