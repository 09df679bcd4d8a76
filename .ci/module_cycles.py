#!/usr/bin/env python3
"""Module cycles inside each crate of the workspace: exits 1 and names them if any.

    python3 .ci/module_cycles.py [CRATE_SRC_DIR ...]   (default: every member's src/)

It looks at two levels. A top-level module is a file's path under src/ at the crate's top
level (`step`, `exec`, `api`): its own file and everything under its directory; it depends
on another when its code names `crate::other` (in a `use` or a path). Within a directory
module (`api/`, `exec/`), each child depends on a sibling it names as `super::sibling` or
`crate::dir::sibling`.
Tests (`#[cfg(test)]` to the end of a file) are left out: a test may use its neighbours.
A dependency of a module on its own parent (`super::`) is the normal shape and not counted.
"""
import re
import tomllib
import sys
from pathlib import Path



def top_module(src: Path, f: Path) -> str:
    rel = f.relative_to(src).with_suffix("")
    parts = rel.parts
    if parts[0] in ("lib", "main"):
        return "<root>"
    return parts[0]


def code_of(f: Path) -> str:
    text = f.read_text()
    i = text.find("#[cfg(test)]")
    if i >= 0:
        text = text[:i]
    # Comments (doc and line) name modules without depending on them.
    return re.sub(r"//[^\n]*", "", text)


def graph(src: Path) -> dict:
    deps = {}
    tops = {top_module(src, f) for f in src.rglob("*.rs")}
    for f in src.rglob("*.rs"):
        me = top_module(src, f)
        deps.setdefault(me, set())
        code = code_of(f)
        for m in re.finditer(r"\bcrate::([a-z_][a-z0-9_]*)", code):
            other = m.group(1)
            if other in tops and other != me:
                deps[me].add(other)
        # `use crate::{a, b::c}` groups
        for g in re.finditer(r"\bcrate::\{([^}]*)\}", code):
            for name in re.findall(r"(?:^|,)\s*([a-z_][a-z0-9_]*)", g.group(1)):
                if name in tops and name != me:
                    deps[me].add(name)
    deps.pop("<root>", None)
    for d in deps.values():
        d.discard("<root>")
    return deps


def child_graphs(src: Path):
    """For each directory module, the dependencies among its children."""
    for d in sorted(p for p in src.iterdir() if p.is_dir()):
        def child(f):
            return f.stem if f.parent == d else f.relative_to(d).parts[0]
        files = [f for f in d.rglob("*.rs") if not (f.parent == d and f.name == "mod.rs")]
        mods = {child(f) for f in files}
        deps = {m: set() for m in mods}
        for f in files:
            me, code = child(f), code_of(f)
            names = re.findall(r"\bsuper::([a-z_][a-z0-9_]*)", code)
            names += re.findall(r"\bcrate::%s::([a-z_][a-z0-9_]*)" % d.name, code)
            for g in re.finditer(r"\bsuper::\{([^}]*)\}", code):
                names += re.findall(r"(?:^|,)\s*([a-z_][a-z0-9_]*)", g.group(1))
            deps[me] |= {n for n in names if n in mods and n != me}
        yield d.name, deps


def cycles(deps: dict) -> list:
    found, index, low, stack, on = [], {}, {}, [], set()

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in deps.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(deps):
        if v not in index:
            visit(v)
    return found


def main() -> int:
    root = Path(__file__).resolve().parent.parent
    # Every member of the workspace, read from its Cargo.toml so that a new crate is not missed.
    with open(root / "Cargo.toml", "rb") as f:
        members = tomllib.load(f)["workspace"]["members"]
    dirs = [Path(a) for a in sys.argv[1:]] or [root / c / "src" for c in members]
    bad = 0
    for src in dirs:
        graphs = [("", graph(src))] + [(f"{d}/", g) for d, g in child_graphs(src)]
        for where, deps in graphs:
            for comp in cycles(deps):
                bad += 1
                names = ", ".join(where + m for m in comp)
                print(f"{src.parent.name}: modules that depend on each other: {names}")
                for m in comp:
                    print(f"  {m} -> {', '.join(sorted(deps[m] & set(comp)))}")
    if bad == 0:
        print(f"no module cycle in {len(dirs)} crates")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
