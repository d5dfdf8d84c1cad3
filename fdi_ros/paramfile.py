"""ROS parameter files without ROS: read ``node: ros__parameters: …`` YAML, find shipped files.

The core tools (``fdi eval``, ``fdi calibrate``) read the same YAML files the nodes load
with ``--params-file``. ``load_params(path, node)`` merges the ``/**`` wildcard section and
the node's own section (the node's wins), as ROS does. ``config_path(name)`` and
``bag_path(name)`` locate shipped files: the ament share directory, ``sys.prefix/share``
(pip install) or the source tree (editable install).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import yaml


class ParamFileError(ValueError):
    pass


def load_params(path, node: str) -> dict:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ParamFileError(f"cannot read parameter file {path}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise ParamFileError(f"parameter file {path} is not a text (UTF-8) YAML file") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        at = f" (line {where.line + 1}, column {where.column + 1})" if where is not None else ""
        what = " ".join(str(getattr(e, "problem", None) or e).split())
        raise ParamFileError(f"parameter file {path} is not valid YAML{at}: {what}") from None
    if not isinstance(doc, dict):
        raise ParamFileError(f"parameter file {path}: expected a map of node names")
    if any(not isinstance(k, str) for k in doc):
        raise ParamFileError(f"parameter file {path}: section names must be strings, "
                             f"got {sorted(map(repr, doc))}")
    out: dict = {}
    found = False
    for key in ("/**", "/**/" + node.lstrip("/"), node, "/" + node.lstrip("/")):
        sec = doc.get(key)
        if sec is None:
            continue
        if not isinstance(sec, dict) or not isinstance(sec.get("ros__parameters", {}), dict):
            raise ParamFileError(f"parameter file {path}: section {key!r} needs a 'ros__parameters' map")
        out.update(_flatten(sec.get("ros__parameters") or {}))
        found = found or key != "/**"
    if not found:
        raise ParamFileError(f"parameter file {path} has no section for node {node!r} "
                             f"(sections: {sorted(doc)})")
    _warn_unknown_sections(path, doc, node)
    return out


#: the node names of fdi_ros that read a parameter file section (``fdi_listener``/``fdi_monitor``:
#: the monitor's own listener node, which reads none but may share a file)
NODE_NAMES = ("estimator", "detector", "replay", "fdi_listener", "fdi_monitor")


def unknown_sections(doc, nodes=NODE_NAMES) -> list:
    """Section names of a parameter file ``doc`` that name no node of fdi_ros (a misspelt
    ``estimatr:`` or ``/**/detecter:``): no node reads them, their values are silently
    unused. ``/**`` (every node) is always known; a section's node is its last path part."""
    if not isinstance(doc, dict):
        return []
    out = []
    for key in doc:
        if not isinstance(key, str):
            continue
        name = key.rstrip("/").rsplit("/", 1)[-1]
        if name in ("**", "*") or name in nodes:
            continue
        out.append(key)
    return out


_warned: set = set()


def _warn_unknown_sections(path, doc, node) -> None:
    """One stderr line per file with sections no fdi_ros node reads (see unknown_sections)."""
    bad = unknown_sections(doc, NODE_NAMES + (node.lstrip("/").rsplit("/", 1)[-1],))
    key = str(Path(path).resolve())
    if bad and key not in _warned:
        _warned.add(key)
        print(f"warning: parameter file {path}: section(s) {bad} name no fdi_ros node "
              f"({', '.join(NODE_NAMES[:3])}); their values are not used (misspelt?)",
              file=sys.stderr)


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def _share_dirs():
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            yield Path(prefix) / "share" / "fdi_ros"
    yield Path(sys.prefix) / "share" / "fdi_ros"
    yield Path(__file__).resolve().parent.parent  # source tree (editable install)


def _find(sub: str, name: str) -> Path:
    p = Path(name)
    if p.exists():
        return p
    for base in _share_dirs():
        for cand in (base / sub / name, base / sub / (name + ".yaml")):
            if cand.exists():
                return cand
    avail = sorted({c.name[:-5] if c.name.endswith(".yaml") else c.name
                    for base in _share_dirs() if (base / sub).is_dir()
                    for c in (base / sub).iterdir()
                    if (c.suffix == ".yaml") == (sub == "config") and not c.name.endswith(".md")})
    raise FileNotFoundError(f"no {sub[:-1] if sub.endswith('s') else sub} named {name!r} "
                            f"(available: {', '.join(avail) or 'none'}; looked in "
                            f"{', '.join(str(b / sub) for b in _share_dirs())})")


def config_path(name: str) -> Path:
    return _find("config", name)


def bag_path(name: str) -> Path:
    return _find("bags", name)
