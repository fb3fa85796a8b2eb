"""The method registry: ``configs/method/*.yaml``, each a (solver, integrator) pair, and — for the ones
with a ``table_row`` — how the tables, the figures, the bench and the experiments show them. Adding a
method YAML with a ``table_row`` adds its row to Tables I–IV (group ``paper``) or to the peer rows and
aggregates (group ``peer``), its runs to the experiments that sweep ``${methods:<group>}`` (table1, claims,
peers) and its entry to `make bench`. Light on purpose (OmegaConf only): `runners.solve` registers the
``methods`` resolver before Hydra composes a configuration."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from omegaconf import OmegaConf

METHOD_DIR = Path(__file__).resolve().parents[1] / "configs" / "method"
GROUPS = ("paper", "peer")


@dataclass(frozen=True)
class Method:
    """One row of the tables: ``configs/method/<name>.yaml`` = (solver, integrator)."""

    name: str
    label: str  # the paper's "Method" column
    integrator_label: str  # the paper's "integrator" column
    solver: str
    integrator: str


def load_methods(method_dir: Path = METHOD_DIR) -> dict[str, tuple[Method, ...]]:
    """``{group: methods in order}`` from the method YAMLs that carry a ``table_row`` (the solver and
    integrator from their ``override /solver`` and ``override /integrator`` defaults).

    Read again only when a file of ``method_dir`` changed (name, size, modification time): the
    ``${methods:…}`` resolver runs at every composition of a sweep's jobs, and parsing the YAMLs
    each time cost ~0.35 s per job."""
    paths = sorted(Path(method_dir).glob("*.yaml"))
    stamp = tuple((p.name, st.st_size, st.st_mtime_ns) for p in paths for st in [p.stat()])
    return dict(_parse_methods(str(method_dir), stamp))


@lru_cache(maxsize=8)
def _parse_methods(method_dir: str, stamp: tuple) -> dict[str, tuple[Method, ...]]:
    """`load_methods` for one state (``stamp``) of the directory."""
    groups: dict[str, list[tuple[int, Method]]] = {}
    for path in sorted(Path(method_dir).glob("*.yaml")):
        cfg = OmegaConf.to_container(OmegaConf.load(path))
        row = cfg.get("table_row")
        if not row:
            continue
        if row.get("group") not in GROUPS:
            raise ValueError(f"{path}: table_row.group must be one of {list(GROUPS)}, got {row.get('group')!r}")
        picks = {k.split("/")[-1]: v for entry in cfg.get("defaults", []) if isinstance(entry, dict)
                 for k, v in entry.items()}
        m = Method(path.stem, str(row["label"]), str(row["integrator_label"]), picks["solver"], picks["integrator"])
        groups.setdefault(str(row["group"]), []).append((int(row["order"]), m))
    return {g: tuple(m for _, m in sorted(ms, key=lambda om: (om[0], om[1].name))) for g, ms in groups.items()}


def sweep_list(group: str, method_dir: Path = METHOD_DIR) -> str:
    """The methods of ``group`` as a sweep value (``a,b,c``): the ``${methods:<group>}`` resolver."""
    found = load_methods(method_dir).get(group, ())
    if not found:
        raise ValueError(f"no method YAML has table_row.group = {group!r} (groups: {list(GROUPS)})")
    return ",".join(m.name for m in found)


def register_resolver() -> None:
    """``${methods:paper}`` / ``${methods:peer}`` in a configuration (experiments' sweep lists)."""
    if not OmegaConf.has_resolver("methods"):
        OmegaConf.register_new_resolver("methods", sweep_list)


_ALL = load_methods()
PAPER: tuple[Method, ...] = _ALL.get("paper", ())
PEER: tuple[Method, ...] = _ALL.get("peer", ())
