#!/usr/bin/env python3
"""Import cycles between the modules of each crate of the workspace.

A module is a source file (`src/a/b.rs` or `src/a/b/mod.rs` is `a::b`; `lib.rs`/`main.rs` is
the crate root). Module M imports module T when M's code, outside `#[cfg(test)] mod tests`,
names a path into T: `use crate::t::…`, `crate::t::f(…)`, `super::…`, `self::…`, or a child
module by its bare name. A path is charged to the longest module it names; a name the target
module only re-exports (`pub use x::Y`) is followed to the module that defines it, so
`use crate::Scene` counts as an import of `scene`, not of the crate root.

A child that uses its parent's items (`use super::Scheduler` in `scheduler/session.rs`) is
Rust's usual layout, the parent being its children's namespace: such child -> ancestor edges
are left out unless `--strict` is given.

Prints every strongly connected component of two or more modules with the edges inside it,
and exits 1 when there is one. Usage: python3 tools/ci/import_cycles.py [--strict] [CRATE_DIR ...]
(default: every workspace member with a src/ folder).
"""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def strip(text: str) -> str:
    """Code without comments, string/char literals and `#[cfg(test)] mod … { … }` blocks."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            i = n if j < 0 else j + 2
        elif c == "r" and re.match(r'r#*"', text[i:i + 10]) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            hashes = re.match(r'r(#*)"', text[i:]).group(1)
            j = text.find('"' + hashes, i + 2 + len(hashes))
            out.append('""')
            i = n if j < 0 else j + 1 + len(hashes)
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append('""')
            i = j + 1
        elif c == "'" and re.match(r"'(\\.|[^\\'])'", text[i:i + 4]):
            out.append("' '")
            i += len(re.match(r"'(\\.[^']*|[^\\'])'", text[i:]).group(0))
        else:
            out.append(c)
            i += 1
    code = "".join(out)
    # Drop test modules: `#[cfg(test)]` followed by `mod name {`, up to its closing brace.
    while True:
        m = re.search(r"#\[cfg\(test\)\]\s*(pub(\([^)]*\))?\s+)?mod\s+\w+\s*\{", code)
        if not m:
            return code
        depth, j = 1, m.end()
        while j < len(code) and depth:
            depth += {"{": 1, "}": -1}.get(code[j], 0)
            j += 1
        code = code[:m.start()] + code[j:]


def modules(src: Path) -> dict:
    """Module path (tuple) -> file, for every .rs file under src/ (bin/ and tests excluded)."""
    mods = {}
    for f in sorted(src.rglob("*.rs")):
        rel = f.relative_to(src).with_suffix("").parts
        if rel[0] == "bin":
            continue
        if rel in (("lib",), ("main",)):
            key = ()
        elif rel[-1] == "mod":
            key = rel[:-1]
        else:
            key = rel
        if rel == ("main",) and (src / "lib.rs").exists():
            continue  # the binary of a library crate: lib.rs is the root
        mods[key] = f
    return mods


def use_paths(code: str):
    """Every path a `use` names, with its `{…}` groups expanded."""
    for m in re.finditer(r"\buse\s+([^;]+);", code):
        yield from expand(re.sub(r"\s+", "", m.group(1)))


def expand(tree: str):
    i = tree.find("{")
    if i < 0:
        yield re.sub(r"\bas\w+$", "", tree.split(" as ")[0])
        return
    prefix, body = tree[:i], tree[i + 1:tree.rfind("}")]
    depth, part, parts = 0, "", []
    for c in body:
        if c == "," and depth == 0:
            parts.append(part)
            part = ""
            continue
        depth += {"{": 1, "}": -1}.get(c, 0)
        part += c
    parts.append(part)
    for p in parts:
        if p == "self":
            yield prefix.rstrip(":")
        elif p:
            yield from expand(prefix + p)


def main(crate_dirs, strict):
    found = False
    for crate in crate_dirs:
        src = crate / "src"
        mods = modules(src)
        codes = {k: strip(f.read_text()) for k, f in mods.items()}
        # Re-exports: module -> {name: absolute path tuple}
        reexports = {}
        for k, code in codes.items():
            for m in re.finditer(r"\bpub(?:\([^)]*\))?\s+use\s+([^;]+);", code):
                for p in expand(re.sub(r"\s+", "", m.group(1))):
                    segs = absolute(p.split("::"), k, mods)
                    if segs is not None and segs:
                        reexports.setdefault(k, {})[segs[-1]] = segs

        def target(segs, seen=0):
            best = max((i for i in range(len(segs) + 1) if tuple(segs[:i]) in mods), default=0)
            mod = tuple(segs[:best])
            rest = segs[best:]
            if rest and seen < 8 and rest[0] in reexports.get(mod, {}):
                return target(list(reexports[mod][rest[0]]) + rest[1:], seen + 1)
            return mod

        edges = {}
        for k, code in codes.items():
            paths = set(use_paths(code))
            paths |= {m.group(0) for m in re.finditer(r"\b(?:crate|super|self)(?:::\w+)+", code)}
            for p in paths:
                segs = absolute(p.replace("*", "").strip(":").split("::"), k, mods)
                if segs is None:
                    continue
                t = target(segs)
                if t != k and (strict or t != k[:len(t)]):
                    edges.setdefault(k, set()).add(t)
        for comp in sccs(list(mods), edges):
            if len(comp) < 2:
                continue
            found = True
            name = lambda m: "::".join(m) or "(root)"
            print(f"{crate.name}: cycle among {', '.join(sorted(name(m) for m in comp))}")
            for a in sorted(comp):
                for b in sorted(edges.get(a, ())):
                    if b in comp:
                        print(f"    {name(a)} -> {name(b)}")
    if not found:
        print(("no import cycles" + (" (strict)" if strict else "")) + " in " + ", ".join(c.name for c in crate_dirs))
    return 1 if found else 0


def absolute(segs, here, mods):
    """A path's segments from the crate root, or None for another crate's path."""
    segs = [s for s in segs if s]
    if not segs:
        return None
    if segs[0] == "crate":
        return segs[1:]
    if segs[0] in ("super", "self"):
        base = list(here)
        while segs and segs[0] in ("super", "self"):
            if segs[0] == "super":
                base = base[:-1]
            segs = segs[1:]
        return base + segs
    if tuple(here) + (segs[0],) in mods:  # a child module named bare
        return list(here) + segs
    return None


def sccs(nodes, edges):
    """Tarjan's strongly connected components."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    sys.setrecursionlimit(10000)

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            out.append(comp)

    for v in nodes:
        if v not in index:
            visit(v)
    return out


if __name__ == "__main__":
    args = sys.argv[1:]
    strict = "--strict" in args
    dirs = [Path(a).resolve() for a in args if a != "--strict"]
    if not dirs:
        members = re.search(r"members\s*=\s*\[([^\]]*)\]", (ROOT / "Cargo.toml").read_text()).group(1)
        dirs = [ROOT / m for m in re.findall(r'"([^"]+)"', members) if (ROOT / m / "src").is_dir()]
    sys.exit(main(dirs, strict))
