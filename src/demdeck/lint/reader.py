"""Read a deck as LIGGGHTS/LAMMPS do: `&` continuation, `#` comments outside quotes, `include`,
`$x`/`${name}`/`$(expr)` substitution, and the variables that can be evaluated without running."""

from __future__ import annotations

import ast
import math
import operator
import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Line:
    """One logical line: where it starts, its text without the comment, and the comment."""

    file: Path
    line: int
    text: str
    comment: str = ""
    raw: str = ""


@dataclass
class Command:
    file: Path
    line: int
    words: list[str]
    comment: str = ""
    unresolved: bool = False       # a variable could not be evaluated: numbers may be wrong
    raw: str = ""

    @property
    def name(self) -> str:
        return self.words[0] if self.words else ""

    @property
    def args(self) -> list[str]:
        return self.words[1:]


def split_comment(text: str) -> tuple[str, str]:
    """Text before the first `#` that is outside quotes, and the comment after it."""
    quote = None
    i = 0
    while i < len(text):
        if text.startswith('"""', i):
            if quote == '"""':
                quote = None
            elif quote is None:
                quote = '"""'
            i += 3
            continue
        c = text[i]
        if quote is None and c in "\"'":
            quote = c
        elif quote == c:
            quote = None
        elif quote is None and c == "#":
            return text[:i], text[i + 1:]
        i += 1
    return text, ""


def logical_lines(path: Path) -> list[Line]:
    """The deck's lines joined at a trailing `&`, numbered by their first physical line."""
    raw = path.read_bytes().decode("utf-8", errors="replace").splitlines()
    out: list[Line] = []
    i = 0
    while i < len(raw):
        start = i
        text = raw[i]
        while text.rstrip().endswith("&") and i + 1 < len(raw):
            text = text.rstrip()[:-1] + " " + raw[i + 1]
            i += 1
        if text.rstrip().endswith("&"):
            text = text.rstrip()[:-1]
        body, comment = split_comment(text)
        out.append(Line(path, start + 1, body, comment.strip(), "\n".join(raw[start:i + 1])))
        i += 1
    return out


def split_words(text: str) -> list[str]:
    """Whitespace-separated words; quoted text ("...", '...', \"\"\"...\"\"\") is one word."""
    words, i, n = [], 0, len(text)
    while i < n:
        if text[i].isspace():
            i += 1
            continue
        if text.startswith('"""', i):
            j = text.find('"""', i + 3)
            j = n if j < 0 else j
            words.append(text[i + 3:j])
            i = j + 3
            continue
        if text[i] in "\"'":
            q = text[i]
            j = text.find(q, i + 1)
            j = n if j < 0 else j
            words.append(text[i + 1:j])
            i = j + 1
            continue
        j = i
        while j < n and not text[j].isspace():
            j += 1
        words.append(text[i:j])
        i = j
    return words


# ---------------------------------------------------------------- variables
class Unevaluable(Exception):
    pass


_FUNCS = {"sqrt": math.sqrt, "exp": math.exp, "ln": math.log, "log": math.log10, "abs": abs,
          "sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
          "atan": math.atan, "atan2": math.atan2, "ceil": math.ceil, "floor": math.floor, "round": round}
_BIN = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
        ast.Pow: operator.pow, ast.Mod: operator.mod}
_CMP = {ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt, ast.GtE: operator.ge,
        ast.Eq: operator.eq, ast.NotEq: operator.ne}


@dataclass
class Variable:
    name: str
    style: str
    values: list[str]
    line: int = 0


@dataclass
class Variables:
    table: dict[str, Variable] = field(default_factory=dict)

    def define(self, words: list[str], line: int) -> str | None:
        """`variable name style args`; returns a problem sentence or None."""
        if len(words) < 3:
            return "variable needs a name, a style and its arguments"
        name, style, args = words[1], words[2], words[3:]
        if style == "delete":
            self.table.pop(name, None)
            return None
        if style in ("index", "loop", "world", "universe", "uloop", "string", "equal", "atom", "internal",
                     "getenv", "file", "atomfile", "format", "python", "vector", "timer"):
            if style in ("index", "loop", "world", "universe", "uloop") and name in self.table:
                return None  # LAMMPS: an index-style variable that exists already is not redefined
            if style in ("loop", "uloop"):
                args = ["1"] if len(args) == 1 else args[:1]   # `loop N` starts at 1, `loop N1 N2` at N1
            if style in ("equal", "atom", "vector", "string") and not args:
                return f"variable {name} {style} needs a value"
            self.table[name] = Variable(name, style, [" ".join(args)] if style in ("equal", "atom", "vector")
                                        else args, line)
            return None
        return f"variable style '{style}' is not one of index, loop, string, equal, atom, internal, ..."

    def value(self, name: str, depth: int = 0) -> str:
        v = self.table.get(name)
        if v is None:
            raise KeyError(name)
        if depth > 20:
            raise Unevaluable(name)
        if v.style in ("equal", "vector"):
            return _fmt(self.evaluate(v.values[0], depth + 1))
        if v.style == "atom":
            raise Unevaluable(name)
        if v.style == "getenv":
            raise Unevaluable(name)
        if not v.values:
            raise Unevaluable(name)
        return v.values[0]

    def evaluate(self, expr: str, depth: int = 0) -> float:
        text = expr.replace("^", "**").replace("&&", " and ").replace("||", " or ")
        text = re.sub(r"\bPI\b", str(math.pi), text)
        try:
            tree = ast.parse(text.strip(), mode="eval")
        except SyntaxError:
            raise Unevaluable(expr) from None
        return float(self._eval(tree.body, depth))

    def _eval(self, node, depth):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
            return node.value
        if isinstance(node, ast.BinOp) and type(node.op) in _BIN:
            return _BIN[type(node.op)](self._eval(node.left, depth), self._eval(node.right, depth))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = self._eval(node.operand, depth)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _CMP:
            return float(_CMP[type(node.ops[0])](self._eval(node.left, depth),
                                                 self._eval(node.comparators[0], depth)))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCS:
            return _FUNCS[node.func.id](*[self._eval(a, depth) for a in node.args])
        if isinstance(node, ast.Name) and node.id.startswith("v_"):
            try:
                return float(self.value(node.id[2:], depth + 1))
            except (KeyError, ValueError):
                raise Unevaluable(node.id) from None
        raise Unevaluable(ast.dump(node))

    def substitute(self, text: str) -> tuple[str, list[str], bool]:
        """LAMMPS' `$` substitution outside single/triple quotes: (new text, undefined names, unresolved)."""
        out, undefined, unresolved = [], [], False
        i, quote = 0, None
        while i < len(text):
            c = text[i]
            if text.startswith('"""', i):
                quote = None if quote == '"""' else ('"""' if quote is None else quote)
                out.append('"""')
                i += 3
                continue
            if quote is None and c in "\"'":
                quote = c
            elif quote == c:
                quote = None
            if c == "$" and quote not in ("'", '"""') and i + 1 < len(text):
                nxt = text[i + 1]
                if nxt == "{":
                    j = text.find("}", i)
                    name, i2 = (text[i + 2:j], j + 1) if j > 0 else (text[i + 2:], len(text))
                elif nxt == "(":
                    j, level = i + 1, 0
                    while j < len(text):
                        level += {"(": 1, ")": -1}.get(text[j], 0)
                        if level == 0:
                            break
                        j += 1
                    expr = text[i + 2:j]
                    try:
                        out.append(_fmt(self.evaluate(expr)))
                    except (Unevaluable, ZeroDivisionError, OverflowError, ValueError, TypeError):
                        out.append("0")
                        unresolved = True
                    i = j + 1
                    continue
                else:
                    name, i2 = nxt, i + 2
                try:
                    out.append(self.value(name))
                except KeyError:
                    undefined.append(name)
                    out.append("0")
                except (Unevaluable, ZeroDivisionError, OverflowError, ValueError, TypeError):
                    out.append("0")
                    unresolved = True
                i = i2
                continue
            out.append(c)
            i += 1
        return "".join(out), undefined, unresolved


def _fmt(v: float) -> str:
    if float(v).is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(float(v))
