#!/usr/bin/env python3
"""The structure of every crate of the project: import cycles, long modules, long functions.

For each crate (the workspace's members and the crates it excludes, each library and binary target
on its own) the modules are the files reached from the target's root through `mod x;` declarations
(`x.rs`, or `x/mod.rs` for a folder module). Code inside `#[cfg(test)]` modules, comments and string
literals is left out of every measure. Printed:

  (a) every import cycle between modules: a strongly connected component of more than one module in
      the graph whose edges are the `crate::`, `super::` and `self::` paths of a module (in `use`
      declarations, braces expanded, and anywhere in its code), each edge to the longest module
      prefix of the path. A module's paths into its own ancestors are not edges: a folder module's
      parts may use what the folder module owns or re-exports, and the folder module is made of them.
  (b) every module over 600 lines before its first `#[cfg(test)]` module (every line counted,
      blank lines and comments included);
  (c) every `fn` whose body spans more than 100 lines (from the line of `fn` to its closing brace).

Exits with status 1 when there is a cycle; (b) and (c) are warnings.
Usage: python3 scripts/structure.py [ROOT]   (ROOT: the workspace, by default this script's parent's parent)
"""

import re
import sys
import tomllib
from pathlib import Path

MODULE_LINES = 600
FN_LINES = 100


def blank_literals(text):
    """`text` with comments and the insides of string and char literals turned to spaces (newlines kept)."""
    out, i, n = [], 0, len(text)
    keep_lines = lambda s: re.sub(r"[^\n]", " ", s)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i)); i = j
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j): depth, j = depth + 1, j + 2
                elif text.startswith("*/", j): depth, j = depth - 1, j + 2
                else: j += 1
            out.append(keep_lines(text[i:j])); i = j
        elif (m := re.compile(r'b?r(#*)"').match(text, i)) and not (i and (text[i - 1].isalnum() or text[i - 1] == "_")):
            end = text.find('"' + m.group(1), m.end())
            j = n if end < 0 else end + 1 + len(m.group(1))
            out.append('""' + keep_lines(text[i + 2:j])); i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append('"' + keep_lines(text[i + 1:j]) + '"'); i = j + 1
        elif c == "'" and (text.startswith("\\", i + 1) or text.startswith("'", i + 2)):
            j = text.find("'", i + 2 if text[i + 1] != "\\" else i + 3)
            out.append("' '" + " " * (j - i - 2)); i = j + 1
        else:
            out.append(c); i += 1
    return "".join(out)


def matching_brace(text, open_at):
    """The index of the `}` closing the `{` at `open_at`."""
    depth = 0
    for j in range(open_at, len(text)):
        depth += {"{": 1, "}": -1}.get(text[j], 0)
        if depth == 0:
            return j
    return len(text) - 1


TEST_MODULE = re.compile(r"#\[cfg\(test\)\]\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+\w+\s*\{")


def without_tests(code):
    """`code` (literals blanked) with every `#[cfg(test)]` module turned to spaces, and the offset of the first."""
    first = None
    while m := TEST_MODULE.search(code):
        first = m.start() if first is None else first
        end = matching_brace(code, m.end() - 1)
        code = code[:m.start()] + re.sub(r"[^\n]", " ", code[m.start():end + 1]) + code[end + 1:]
    return code, first


class Module:
    def __init__(self, path, name, file):
        self.path, self.name, self.file = path, name, file  # ("model", "emission"), "model::emission", Path
        self.text = file.read_text()
        self.code, first_test = without_tests(blank_literals(self.text))
        self.lines = self.text[:first_test].count("\n") if first_test is not None else self.text.count("\n")
        self.children = re.findall(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*;", self.code, re.M)
        self.is_dir = not path or file.name == "mod.rs"  # its `mod x;` files are beside it, not in a folder of its name


def discover(root_file):
    """Every module of the target whose root is `root_file`, by path."""
    modules, todo = {}, [((), root_file)]
    while todo:
        path, file = todo.pop()
        module = modules[path] = Module(path, "::".join(path) or "crate", file)
        folder = file.parent if module.is_dir else file.with_suffix("")
        for child in module.children:
            for candidate in (folder / f"{child}.rs", folder / child / "mod.rs"):
                if candidate.exists():
                    todo.append((path + (child,), candidate))
                    break
    return modules


def expand_use(tree):
    """The paths of a `use` tree: `a::{b, c::{d, e}}` gives `a::b`, `a::c::d`, `a::c::e`."""
    tree = re.sub(r"\s+", "", re.sub(r"\s+as\s+\w+", "", tree))
    if "{" not in tree:
        return [re.sub(r"::\*$", "", tree)]
    head, inner = tree[:tree.index("{")], tree[tree.index("{") + 1:tree.rindex("}")]
    parts, depth, start = [], 0, 0
    for j, c in enumerate(inner + ","):
        depth += {"{": 1, "}": -1}.get(c, 0)
        if c == "," and depth == 0:
            parts.append(inner[start:j]); start = j + 1
    return [head + p for part in parts if part for p in expand_use(part)]


def resolve(module, segments, modules):
    """The module a path from `module` names (its longest module prefix), or None outside the crate."""
    if segments[0] == "crate":
        base, rest = (), segments[1:]
    elif segments[0] in ("self", "super"):
        base, rest = module.path, segments[1:] if segments[0] == "self" else segments
        while rest and rest[0] == "super":
            base, rest = base[:-1], rest[1:]
    elif segments[0] in module.children:
        base, rest = module.path, segments
    else:
        return None
    target = base
    for segment in rest:
        if target + (segment,) not in modules:
            break
        target += (segment,)
    return target


def edges(module, modules):
    paths = [p.split("::") for tree in re.findall(r"\buse\s+([^;]+);", module.code) for p in expand_use(tree)]
    paths += [m.group(0).split("::") for m in re.finditer(r"(?<![\w:])(?:crate|super|self)(?:::\w+)+", module.code)]
    targets = {resolve(module, [s for s in p if s], modules) for p in paths if p and p[0]}
    return {t for t in targets if t is not None and t != module.path and module.path[:len(t)] != t}


def cycles(modules):
    """Strongly connected components of more than one module (Tarjan)."""
    graph = {p: edges(m, modules) for p, m in modules.items()}
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v); on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w); low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop()); on_stack.discard(component[-1])
            if len(component) > 1:
                found.append(sorted(modules[p].name for p in component))

    sys.setrecursionlimit(10_000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def long_functions(module):
    code = module.code
    for m in re.finditer(r"\bfn\s+(\w+)", code):
        body = re.compile(r"[{;]").search(code, m.end())
        if body and body.group(0) == "{":
            lines = code.count("\n", m.start(), matching_brace(code, body.start())) + 1
            if lines > FN_LINES:
                yield m.group(1), code.count("\n", 0, m.start()) + 1, lines


def targets(crate):
    manifest = tomllib.loads((crate / "Cargo.toml").read_text())
    roots = [manifest.get("lib", {}).get("path", "src/lib.rs"), "src/main.rs"]
    roots += [b["path"] for b in manifest.get("bin", []) if "path" in b] + sorted(str(p.relative_to(crate)) for p in crate.glob("src/bin/*.rs"))
    return manifest["package"]["name"], [crate / r for r in dict.fromkeys(roots) if (crate / r).exists()]


def main():
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent
    workspace = tomllib.loads((root / "Cargo.toml").read_text())["workspace"]
    any_cycle = False
    for member in workspace["members"] + workspace.get("exclude", []):
        name, roots = targets(root / member)
        for root_file in roots:
            modules = discover(root_file)
            found = cycles(modules)
            any_cycle |= bool(found)
            print(f"{name} ({root_file.relative_to(root)}): {len(modules)} modules")
            for component in found:
                print(f"  error: import cycle: {' <-> '.join(component)}")
            for m in modules.values():
                where = m.file.relative_to(root)
                if m.lines > MODULE_LINES:
                    print(f"  warning: {where}: {m.lines} lines before its tests (over {MODULE_LINES})")
                for fn, line, lines in long_functions(m):
                    print(f"  warning: {where}:{line}: fn {fn} is {lines} lines (over {FN_LINES})")
    return 1 if any_cycle else 0


if __name__ == "__main__":
    sys.exit(main())
