"""A virtual environment holding exactly what ``pip install splitinfer[EXTRAS]`` would install,
made in seconds from the distributions already installed here (no download, no torch install).

:func:`closure` walks ``importlib.metadata`` requirements from pyproject.toml's core
``dependencies`` (and the extras asked for) to every distribution they need, markers evaluated
for this interpreter. :func:`build` makes a venv with no system site-packages whose
site-packages holds one ``.pth`` naming a folder of symlinks to exactly those distributions'
files (where a top-level folder is shared with a distribution outside the set, such as
``nvidia/`` or ``__pycache__/``, the folder is made and its own entries linked) and the
checkout, plus a ``bin/splitinfer`` that runs the CLI. A library outside the set cannot be
imported there, so a command that reaches for one fails as it would on a host that installed
only these. :func:`disk_bytes` is what the set takes on disk.

Used by tests/test_light_install.py and benchmarks/install_footprint.py.
"""
from __future__ import annotations

import functools
import os
import subprocess
import sys
import tomllib
from importlib.metadata import Distribution, PackageNotFoundError, distribution, distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _canon(name: str) -> str:
    from packaging.utils import canonicalize_name

    return canonicalize_name(name)


def requirements(extras: tuple[str, ...] = ()) -> list[str]:
    """pyproject's core requirements and those of ``extras``, a self-reference (``splitinfer[a,b]``)
    expanded."""
    from packaging.requirements import Requirement

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    out, todo, seen = list(project["dependencies"]), list(extras), set()
    while todo:
        extra = todo.pop()
        if extra in seen:
            continue
        seen.add(extra)
        for text in project["optional-dependencies"][extra]:
            req = Requirement(text)
            if _canon(req.name) == _canon(project["name"]):
                todo += sorted(req.extras)
            else:
                out.append(text)
    return out


def closure(reqs: list[str]) -> dict[str, Distribution]:
    """Every installed distribution that ``reqs`` need, transitively: canonical name -> it."""
    from packaging.requirements import Requirement

    found: dict[str, Distribution] = {}
    todo = [(Requirement(r), frozenset([""])) for r in reqs]
    done: set[tuple[str, frozenset]] = set()
    while todo:
        req, extras = todo.pop()
        if req.marker is not None and not any(req.marker.evaluate({"extra": e}) for e in extras):
            continue
        name = _canon(req.name)
        wanted = frozenset(["", *req.extras])
        if (name, wanted) in done:
            continue
        done.add((name, wanted))
        try:
            dist = found.get(name) or distribution(name)
        except PackageNotFoundError:
            raise RuntimeError(f"{req} is required but {name} is not installed here") from None
        found[name] = dist
        todo += [(Requirement(r), wanted) for r in dist.requires or []]
    return found


def _tops(dist: Distribution) -> list[tuple[str, ...]]:
    """The distribution's files inside site-packages, as path parts."""
    return [tuple(Path(str(f)).parts) for f in dist.files or [] if not str(f).startswith((".." + os.sep, "/"))]


@functools.lru_cache(maxsize=1)
def _owners() -> dict[tuple[str, ...], frozenset[str]]:
    """A path prefix (1 or 2 parts) inside site-packages -> the distributions with files under it."""
    owners: dict[tuple[str, ...], set[str]] = {}
    for d in distributions():
        name = _canon(d.metadata["Name"])
        for parts in _tops(d):
            for depth in (1, 2):
                if len(parts) >= depth:
                    owners.setdefault(parts[:depth], set()).add(name)
    return {k: frozenset(v) for k, v in owners.items()}


def link_farm(dists: dict[str, Distribution], dest: Path) -> Path:
    """A folder of symlinks to the files of ``dists`` (see the module's docstring)."""
    owners = _owners()
    dest.mkdir(parents=True, exist_ok=True)
    ours = set(dists)
    for name, d in dists.items():
        site = Path(d.locate_file(""))
        for parts in _tops(d):
            if owners[parts[:1]] <= ours:
                link = parts[:1]
            elif len(parts) >= 2 and owners[parts[:2]] <= ours:
                link = parts[:2]
            else:
                link = parts
            target = dest.joinpath(*link)
            if target.is_symlink() or target.exists():
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to(site.joinpath(*link))
    return dest


def build(dest: Path, extras: tuple[str, ...] = ()) -> Path:
    """A venv at ``dest/venv`` with only the install's closure and this checkout; its python."""
    dest = Path(dest)
    venv = dest / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    farm = link_farm(closure(requirements(extras)), dest / "packages")
    python = venv / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "splitinfer-install.pth").write_text(f"{farm}\n{ROOT}\n")
    script = venv / "bin" / "splitinfer"
    script.write_text(f"#!{python}\nimport sys\nfrom splitinfer.cli import main\nsys.exit(main())\n")
    script.chmod(0o755)
    return python


def disk_bytes(dists: dict[str, Distribution]) -> int:
    """Bytes on disk of every file the distributions installed (each file once)."""
    seen, total = set(), 0
    for d in dists.values():
        for f in d.files or []:
            path = Path(d.locate_file(f)).resolve()
            if path in seen:
                continue
            seen.add(path)
            try:
                total += path.stat().st_size
            except OSError:
                pass
    return total


def package_bytes() -> int:
    """What splitinfer's own packages (splitinfer, devices, planner: code, data, policies) take."""
    total = 0
    for pkg in ("splitinfer", "devices", "planner"):
        for path in (ROOT / pkg).rglob("*"):
            if path.is_file() and "__pycache__" not in path.parts:
                total += path.stat().st_size
    return total
