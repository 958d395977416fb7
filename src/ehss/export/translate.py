"""A strict translator of the package's compiled Python functions to C99.

The control laws and the plant are numba functions on flat float64 vectors; their Python
source is the one definition of the numerics. This module reads that source (the
``py_func`` of each numba dispatcher), checks that it stays inside a small subset and
writes the same operations, in the same order, as C99. Anything outside the subset is a
:class:`TranslationError` naming the function and the line, never a silent approximation
(docs/export.md, section "One source").

The subset:

- float and integer arithmetic (``+ - * /``, unary ``-``), comparisons (chained ones
  too), ``and``, ``or``, ``not``, conditional expressions, ``if``/``elif``/``else``;
- ``for i in range(n)`` (one to three integer arguments);
- scalar locals (double, integer, boolean, unsigned 64-bit where ``np.uint64`` makes one),
  plain and augmented assignment, tuple assignment, small local tuples indexed by an
  integer;
- indexing a flat array argument by an integer expression, and passing ``a[k:]`` on;
- calls of ``math.sqrt``/``exp``/``log``/``sin``/``cos``/``tanh``/``floor``/``copysign``,
  ``abs``, ``min``, ``max`` (numba's semantics: ``max(a, b)`` is ``b > a ? b : a``),
  ``int``, ``float``, ``np.uint64``; calls of other functions of the package, translated
  in turn (one returning a tuple writes its entries through pointers);
- module-level numbers (the named slot constants) are written as literals with their
  name in a comment.

Floating-point semantics: the C is meant for ``-ffp-contract=off`` (no fused
multiply-add, which numba does not emit either) and the same libm; then every operation
rounds as numba's does.
"""

from __future__ import annotations

import ast
import inspect
import math
import re
import textwrap
import types

__all__ = ["TranslationError", "Translator"]

_C_RESERVED = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
    "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
    "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch",
    "typedef", "union", "unsigned", "void", "volatile", "while", "sqrt", "exp", "log", "sin",
    "cos", "tanh", "floor", "fabs", "copysign", "pow", "isnan", "isinf", "isfinite", "y0",
    "y1", "yn", "j0", "j1", "jn", "main", "NAN", "INFINITY",
}  # fmt: skip

_MATH_FUNCS = {
    "sqrt": 1, "exp": 1, "log": 1, "sin": 1, "cos": 1, "tanh": 1, "floor": 1, "copysign": 2,
    "fabs": 1,
}  # fmt: skip

_ARITH = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_BITS = {ast.BitXor: "^", ast.RShift: ">>", ast.LShift: "<<", ast.BitAnd: "&", ast.BitOr: "|"}
_PREC = {ast.Add: 1, ast.Sub: 1, ast.Mult: 2, ast.Div: 2}
_CMP = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}

# C types of the translated values
REAL, INT, BOOL, U64, PTR = "real", "int", "bool", "u64", "ptr"


class TranslationError(ValueError):
    """A construct outside the translatable subset (function, line and what)."""


def _fmt_int(v: int) -> str:
    if v > 2**63 - 1:
        return f"{v:#x}ULL"
    return str(v)


class _Func:
    """One translated function: C name, signature, body lines, whether it returns a tuple."""

    def __init__(self, cname, params, ptypes, ret, n_ret, lines, written):
        self.cname, self.params, self.ptypes = cname, params, ptypes
        self.ret, self.n_ret, self.lines = ret, n_ret, lines
        self.written = written  # per argument: an array the function writes


class Translator:
    """Translate Python functions (and everything they call) to C99 ``static`` functions.

    ``real`` is the C floating type ("double" or "float"); ``bind`` maps a name the
    translated source calls to the function it stands for (the step of the digital loop
    calls ``law`` and ``project``, bound to one controller's). Functions are emitted callees
    first by :meth:`emit`.
    """

    def __init__(self, real: str = "double", bind: dict | None = None):
        if real not in ("double", "float"):
            raise ValueError(f"real must be 'double' or 'float', got {real!r}")
        self.real = real
        self.bind = dict(bind or {})
        self.funcs: dict[object, _Func] = {}
        self.order: list[object] = []
        self._active: set = set()

    # -- public -------------------------------------------------------------------------
    def add(self, func, ptypes: list[str], cname: str | None = None) -> str:
        """Translate ``func`` with argument types ``ptypes`` (REAL, INT, BOOL, U64, PTR);
        return its C name."""
        py = _py_func(func)
        if py in self.funcs:
            f = self.funcs[py]
            if f.ptypes != list(ptypes):
                raise TranslationError(
                    f"{_where(py)}: called with argument types {ptypes}, earlier {f.ptypes}"
                )
            return f.cname
        if py in self._active:
            raise TranslationError(f"{_where(py)}: recursion is outside the subset")
        self._active.add(py)
        try:
            fn = _FunctionTranslator(self, py, list(ptypes), cname or _cname(py))
            self.funcs[py] = fn.run()
        finally:
            self._active.discard(py)
        self.order.append(py)
        return self.funcs[py].cname

    def signature(self, func) -> tuple[str, int]:
        """(C return type, number of tuple entries; 0 for a scalar) of a translated function."""
        f = self.funcs[_py_func(func)]
        return f.ret, f.n_ret

    def emit(self, public: tuple = ()) -> str:
        """The C text of every translated function; those in ``public`` are not static."""
        out = []
        keep = {_py_func(f) for f in public}
        for py in self.order:
            f = self.funcs[py]
            storage = "" if py in keep else "static "
            out.append(f"/* {py.__module__}.{py.__qualname__} */")
            out.append(f"{storage}{self._proto(f)}")
            out.append("{")
            out.extend(f.lines)
            out.append("}")
            out.append("")
        return "\n".join(out)

    def prototype(self, func) -> str:
        return self._proto(self.funcs[_py_func(func)]) + ";"

    # -- helpers ------------------------------------------------------------------------
    def ctype(self, t: str) -> str:
        return {REAL: self.real, INT: "int64_t", BOOL: "int", U64: "uint64_t",
                PTR: f"{self.real} *"}[t]  # fmt: skip

    def _proto(self, f: _Func) -> str:
        args = [(("" if w else "const ") if t == PTR else "")
                + f"{self.ctype(t)}{'' if t == PTR else ' '}{p}"
                for p, t, w in zip(f.params, f.ptypes, f.written, strict=True)]  # fmt: skip
        ret = "void" if f.n_ret or f.ret in (None, "void") else self.ctype(f.ret)
        if f.n_ret:
            args += [f"{self.ctype(t)} *out{i}" for i, t in enumerate(f.ret)]
        return f"{ret} {f.cname}({', '.join(args) or 'void'})"

    def literal(self, v: float) -> str:
        if math.isnan(v):
            return "NAN"
        if math.isinf(v):
            return "INFINITY" if v > 0 else "(-INFINITY)"
        s = repr(float(v))
        if "e" not in s and "." not in s:
            s += ".0"
        return s + ("f" if self.real == "float" else "")

    def math_name(self, name: str) -> str:
        return name + ("f" if self.real == "float" else "")


def _py_func(func):
    py = getattr(func, "py_func", func)
    if not isinstance(py, types.FunctionType):
        raise TranslationError(f"{func!r} is not a Python or numba function")
    return py


def _where(py, node=None) -> str:
    line = py.__code__.co_firstlineno + (node.lineno - 1 if node is not None else 0)
    return f"{py.__module__}.{py.__qualname__} (line {line})"


def _cname(py) -> str:
    mod = py.__module__.rsplit(".", 1)[-1].lstrip("_")
    return f"{mod}_{py.__name__.lstrip('_')}"


class _FunctionTranslator:
    """The translation of one function body (see :class:`Translator`)."""

    def __init__(self, tr: Translator, py, ptypes, cname):
        self.tr, self.py, self.cname = tr, py, cname
        src = textwrap.dedent(inspect.getsource(py))
        tree = ast.parse(src)
        self.fdef = tree.body[0]
        if not isinstance(self.fdef, ast.FunctionDef):
            raise TranslationError(f"{_where(py)}: not a plain function definition")
        a = self.fdef.args
        if a.vararg or a.kwarg or a.kwonlyargs or a.posonlyargs:
            raise TranslationError(f"{_where(py)}: only positional arguments are translatable")
        self.params = [x.arg for x in a.args]
        n_default = len(a.defaults)
        if len(ptypes) < len(self.params) - n_default or len(ptypes) > len(self.params):
            raise TranslationError(
                f"{_where(py)}: takes {len(self.params)} arguments, called with {len(ptypes)}"
            )
        self.params = self.params[: len(ptypes)]
        self.ptypes = list(ptypes)
        self.vars: dict[str, str] = dict(zip(self.params, ptypes, strict=True))
        self.locals: dict[str, str] = {}  # name -> type (declared at the top)
        self.tuples: dict[str, int] = {}  # local tuples -> length
        self.ret = None
        self.n_ret = 0
        self.tmp = 0
        self.rename = {p: self._cident(p) for p in self.params}
        self.written: set[str] = set()  # array arguments written here or by a callee

    def err(self, node, msg) -> TranslationError:
        return TranslationError(f"{_where(self.py, node)}: {msg}")

    def _cident(self, name: str) -> str:
        return name + "_" if name in _C_RESERVED or name.startswith("out") else name

    # -- driver ---------------------------------------------------------------------------
    def run(self) -> _Func:
        body = list(self.fdef.body)
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body = body[1:]  # the docstring
        self._returns(body)
        lines = self.block(body, 1)
        decl = []
        for name, t in self.locals.items():
            cn = self.rename[name]
            if name in self.tuples:
                decl.append(f"    {self.tr.real} {cn}[{self.tuples[name]}];")
            else:
                zero = self.tr.literal(0.0) if t == REAL else "0"
                decl.append(f"    {self.tr.ctype(t)} {cn} = {zero};")
        used = {n.id for n in ast.walk(ast.Module(body=body, type_ignores=[]))
                if isinstance(n, ast.Name)}  # fmt: skip
        decl += [f"    (void){self.rename[p]};  /* unused */" for p in self.params if p not in used]
        written = [p in self.written for p in self.params]
        return _Func(self.cname, [self.rename[p] for p in self.params], self.ptypes,
                     self.ret, self.n_ret, decl + lines, written)  # fmt: skip

    def _returns(self, body):
        """Find whether the function returns a tuple (and of how many entries)."""
        for node in ast.walk(ast.Module(body=body, type_ignores=[])):
            if isinstance(node, ast.Return) and isinstance(node.value, ast.Tuple):
                n = len(node.value.elts)
                if self.n_ret and n != self.n_ret:
                    raise self.err(node, "returns tuples of different lengths")
                self.n_ret = n

    # -- statements -----------------------------------------------------------------------
    def block(self, stmts, depth) -> list[str]:
        out = []
        for s in stmts:
            out.extend(self.stmt(s, depth))
        return out

    def stmt(self, s, depth) -> list[str]:
        ind = "    " * depth
        if isinstance(s, ast.Expr):
            if isinstance(s.value, ast.Constant) and isinstance(s.value.value, str):
                return []  # a string statement: documentation
            if isinstance(s.value, ast.Call):
                code, _ = self.call(s.value, statement=True)
                return [f"{ind}{code};"]
            raise self.err(s, "an expression statement that is not a call")
        if isinstance(s, ast.Assign):
            if len(s.targets) != 1:
                raise self.err(s, "chained assignment")
            return [ind + ln for ln in self.assign(s.targets[0], s.value, s)]
        if isinstance(s, ast.AugAssign):
            op = _ARITH.get(type(s.op)) or _BITS.get(type(s.op))
            if op is None:
                raise self.err(s, f"augmented operator {type(s.op).__name__}")
            target, ttype = self.lvalue(s.target, s)
            val, vt = self.expr(s.value)
            if op == "/" and ttype != REAL:
                raise self.err(s, "in-place division of an integer")
            return [f"{ind}{target} {op}= {val};"]
        if isinstance(s, ast.If):
            test, _ = self.expr(s.test)
            out = [f"{ind}if ({_strip(test)}) {{"] + self.block(s.body, depth + 1)
            orelse = s.orelse
            while len(orelse) == 1 and isinstance(orelse[0], ast.If):
                t2, _ = self.expr(orelse[0].test)
                out += [f"{ind}}} else if ({_strip(t2)}) {{"]
                out += self.block(orelse[0].body, depth + 1)
                orelse = orelse[0].orelse
            if orelse:
                out += [f"{ind}}} else {{"] + self.block(orelse, depth + 1)
            return out + [f"{ind}}}"]
        if isinstance(s, ast.For):
            return self.for_(s, depth)
        if isinstance(s, ast.Return):
            return self.return_(s, ind)
        if isinstance(s, ast.Pass):
            return []
        raise self.err(s, f"statement {type(s).__name__} is outside the subset")

    def for_(self, s, depth) -> list[str]:
        ind = "    " * depth
        it = s.iter
        if not (isinstance(it, ast.Call) and isinstance(it.func, ast.Name)
                and it.func.id == "range" and 1 <= len(it.args) <= 3 and not s.orelse):  # fmt: skip
            raise self.err(s, "only 'for NAME in range(...)' loops are translatable")
        if not isinstance(s.target, ast.Name):
            raise self.err(s, "the loop variable must be a name")
        args = []
        for a in it.args:
            code, t = self.expr(a)
            if t != INT:
                raise self.err(s, "range() of a non-integer")
            args.append(code)
        start, stop, step = ("0", args[0], "1") if len(args) == 1 else (
            args[0], args[1], args[2] if len(args) == 3 else "1")  # fmt: skip
        if step.lstrip("-") != step:
            raise self.err(s, "a negative range step")
        name = s.target.id
        self.declare(name, INT, s)
        v = self.rename[name]
        head = f"{ind}for ({v} = {start}; {v} < {stop}; {v} += {step}) {{"
        return [head] + self.block(s.body, depth + 1) + [f"{ind}}}"]

    def return_(self, s, ind) -> list[str]:
        if s.value is None:
            if self.ret not in (None, "void") and not self.n_ret:
                raise self.err(s, "returns a value and nothing")
            self.ret = self.ret or "void"
            return [f"{ind}return;"]
        if self.n_ret:
            if not isinstance(s.value, ast.Tuple):
                raise self.err(s, "returns a tuple and a scalar")
            out, types_ = [], []
            for i, e in enumerate(s.value.elts):
                code, t = self.expr(e)
                types_.append(REAL if t == INT else t)
                out.append(f"{ind}*out{i} = {_strip(code)};")
            self._set_ret(types_, s)
            return out + [f"{ind}return;"]
        code, t = self.expr(s.value)
        if t == PTR:
            raise self.err(s, "returns an array")
        self._set_ret(t, s)
        return [f"{ind}return {_strip(code)};"]

    def _set_ret(self, t, node):
        if self.ret is None:
            self.ret = t
        elif self.ret != t:
            # an integer and a float return unify to the float, as numba types them
            if {self.ret, t} == {REAL, INT}:
                self.ret = REAL
            else:
                raise self.err(node, f"returns {t}, earlier {self.ret}")

    def declare(self, name, t, node):
        if name in self.vars and self.vars[name] != t:
            old = self.vars[name]
            if {old, t} == {REAL, INT} and old == REAL:
                return  # an integer stored into a float local (converted, as numba does)
            raise self.err(node, f"local {name!r} is {old} and {t}")
        if name in self.params and name not in self.locals:
            self.vars[name] = t
            return
        self.vars[name] = t
        self.locals.setdefault(name, t)
        self.rename.setdefault(name, self._cident(name))

    def assign(self, target, value, node) -> list[str]:
        if isinstance(target, ast.Tuple):
            names = target.elts
            if isinstance(value, ast.Tuple):
                if len(value.elts) != len(names):
                    raise self.err(node, "tuple assignment of different lengths")
                vals = [self.expr(v) for v in value.elts]
                # Python evaluates every right-hand side before it assigns: temporaries
                # where a target is read on the right
                read = {n.id for v in value.elts for n in ast.walk(v) if isinstance(n, ast.Name)}
                written = {_target_name(t) for t in names}
                if read & written:
                    out, tmps = [], []
                    for code, t in vals:
                        tmp = f"tmp{self.tmp}"
                        self.tmp += 1
                        self.locals[tmp] = t
                        self.vars[tmp] = t
                        self.rename[tmp] = tmp
                        out.append(f"{tmp} = {_strip(code)};")
                        tmps.append((tmp, t))
                    vals = tmps
                else:
                    out = []
                for tgt, (code, t) in zip(names, vals, strict=True):
                    out.append(self._store(tgt, code, t, node))
                return out
            if isinstance(value, ast.Call):
                code, rtypes = self.call(value, targets=names)
                return [f"{code};"]
            raise self.err(node, "tuple assignment from something other than a tuple or call")
        if isinstance(value, ast.Tuple):
            if not isinstance(target, ast.Name):
                raise self.err(node, "a tuple stored into an array element")
            vals = [self.expr(v) for v in value.elts]
            if any(t != REAL for _, t in vals):
                raise self.err(node, "a local tuple of non-float entries")
            name = target.id
            self.declare(name, REAL, node)
            self.tuples[name] = len(vals)
            cn = self.rename[name]
            return [f"{cn}[{i}] = {_strip(c)};" for i, (c, _) in enumerate(vals)]
        code, t = self.expr(value)
        return [self._store(target, code, t, node)]

    def _store(self, target, code, t, node) -> str:
        if isinstance(target, ast.Name):
            if t == PTR:
                raise self.err(node, "an array bound to a local name")
            self.declare(target.id, t, node)
            return f"{self.rename[target.id]} = {_strip(code)};"
        lv, _ = self.lvalue(target, node)
        return f"{lv} = {_strip(code)};"

    def lvalue(self, target, node) -> tuple[str, str]:
        if isinstance(target, ast.Name):
            if target.id not in self.vars:
                raise self.err(node, f"{target.id!r} is updated before it is assigned")
            return self.rename[target.id], self.vars[target.id]
        if isinstance(target, ast.Subscript):
            code, t = self.expr(target)
            if isinstance(target.value, ast.Name):
                self.written.add(target.value.id)
            return code, t
        raise self.err(node, f"assignment to {type(target).__name__}")

    # -- expressions ----------------------------------------------------------------------
    def expr(self, e, prec=0) -> tuple[str, str]:
        """(C code, type) of an expression; ``prec`` is the parent's precedence."""
        if isinstance(e, ast.Constant):
            v = e.value
            if isinstance(v, bool):
                return ("1" if v else "0"), BOOL
            if isinstance(v, int):
                return _fmt_int(v), INT
            if isinstance(v, float):
                return self.tr.literal(v), REAL
            raise self.err(e, f"constant {v!r}")
        if isinstance(e, ast.Name):
            return self.name(e)
        if isinstance(e, ast.Attribute):
            return self.attribute(e)
        if isinstance(e, ast.BinOp):
            return self.binop(e, prec)
        if isinstance(e, ast.UnaryOp):
            if isinstance(e.op, ast.USub):
                code, t = self.expr(e.operand, 3)
                if t not in (REAL, INT):
                    raise self.err(e, "negation of a non-number")
                return (f"-({code})" if code.startswith("-") else f"-{code}"), t
            if isinstance(e.op, ast.Not):
                code, _ = self.expr(e.operand, 3)
                return f"!{_paren(code)}", BOOL
            if isinstance(e.op, ast.UAdd):
                return self.expr(e.operand, prec)
            raise self.err(e, f"unary {type(e.op).__name__}")
        if isinstance(e, ast.Compare):
            parts = []
            left, _ = self.expr(e.left)
            for op, right in zip(e.ops, e.comparators, strict=True):
                if type(op) not in _CMP:
                    raise self.err(e, f"comparison {type(op).__name__}")
                rcode, _ = self.expr(right)
                parts.append(f"{_paren(left)} {_CMP[type(op)]} {_paren(rcode)}")
                left = rcode
            return "(" + " && ".join(parts) + ")", BOOL
        if isinstance(e, ast.BoolOp):
            op = " && " if isinstance(e.op, ast.And) else " || "
            return "(" + op.join(_paren(self.expr(v)[0]) for v in e.values) + ")", BOOL
        if isinstance(e, ast.IfExp):
            test, _ = self.expr(e.test)
            a, ta = self.expr(e.body)
            b, tb = self.expr(e.orelse)
            t = ta if ta == tb else (REAL if {ta, tb} <= {REAL, INT} else None)
            if t is None:
                raise self.err(e, f"conditional of {ta} and {tb}")
            return f"({_paren(test)} ? {_paren(a)} : {_paren(b)})", t
        if isinstance(e, ast.Subscript):
            return self.subscript(e)
        if isinstance(e, ast.Call):
            code, t = self.call(e)
            if isinstance(t, list):
                raise self.err(e, "a tuple-valued call used as a value")
            return code, t
        raise self.err(e, f"expression {type(e).__name__} is outside the subset")

    def name(self, e) -> tuple[str, str]:
        n = e.id
        if n in self.vars:
            return self.rename[n], self.vars[n]
        v = self.global_(n, e)
        if isinstance(v, bool):
            return ("1" if v else "0"), BOOL
        if isinstance(v, int):
            return f"{_fmt_int(v)} /* {n} */", INT
        if isinstance(v, float):
            return f"{self.tr.literal(v)} /* {n} */", REAL
        raise self.err(e, f"{n!r} is neither a local nor a module-level number")

    def global_(self, n, node):
        if n in self.tr.bind:
            return self.tr.bind[n]
        g = self.py.__globals__
        if n in g:
            return g[n]
        import builtins

        if hasattr(builtins, n):
            return getattr(builtins, n)
        raise self.err(node, f"name {n!r} is not defined")

    def attribute(self, e) -> tuple[str, str]:
        if isinstance(e.value, ast.Name):
            mod = self.global_(e.value.id, e) if e.value.id not in self.vars else None
            if mod is math:
                if e.attr == "pi":
                    return self.tr.literal(math.pi), REAL
                if e.attr == "nan":
                    return "NAN", REAL
                if e.attr == "inf":
                    return "INFINITY", REAL
        raise self.err(e, f"attribute {ast.unparse(e)!r} is outside the subset")

    def binop(self, e, prec) -> tuple[str, str]:
        op = type(e.op)
        if op in _ARITH:
            p = _PREC[op]
            a, ta = self.expr(e.left, p)
            b, tb = self.expr(e.right, p + 1)
            if PTR in (ta, tb) or BOOL in (ta, tb):
                raise self.err(e, f"arithmetic on {ta} and {tb}")
            if U64 in (ta, tb):
                if ta != tb or op is ast.Div:
                    raise self.err(e, "unsigned arithmetic mixed with other types")
                t = U64
            elif op is ast.Div:
                t = REAL
                if ta == INT and tb == INT:  # Python's true division of integers
                    a, b = f"({self.tr.real}){_paren(a)}", f"({self.tr.real}){_paren(b)}"
            else:
                t = REAL if REAL in (ta, tb) else INT
            code = f"{a} {_ARITH[op]} {b}"
            return (f"({code})" if p < prec else code), t
        if op is ast.Pow:
            # numba evaluates float ** float by libm's pow; an integer or literal exponent
            # it may expand into products, so only a computed float exponent is translated
            a, ta = self.expr(e.left)
            b, tb = self.expr(e.right)
            if ta != REAL or tb != REAL or isinstance(e.right, ast.Constant):
                raise self.err(e, "'**' is translated only as float ** (a computed float)")
            return f"{self.tr.math_name('pow')}({_strip(a)}, {_strip(b)})", REAL
        if op in _BITS:
            a, ta = self.expr(e.left, 9)
            b, tb = self.expr(e.right, 9)
            if ta != U64 or tb != U64:
                raise self.err(e, "bit operations are translated on np.uint64 values only")
            return f"({_paren(a)} {_BITS[op]} {_paren(b)})", U64
        raise self.err(e, f"operator {op.__name__} is outside the subset (no '//', '%')")

    def subscript(self, e) -> tuple[str, str]:
        if not isinstance(e.value, ast.Name):
            raise self.err(e, "indexing of something other than a name")
        n = e.value.id
        if isinstance(e.slice, ast.Slice):
            raise self.err(e, "a slice used other than as a call argument")
        idx, ti = self.expr(e.slice)
        if ti != INT:
            raise self.err(e, "an index that is not an integer")
        if n in self.tuples:
            return f"{self.rename[n]}[{_strip(idx)}]", REAL
        if self.vars.get(n) != PTR:
            raise self.err(e, f"{n!r} is not an array argument")
        return f"{self.rename[n]}[{_strip(idx)}]", REAL

    def arg(self, a) -> tuple[str, str]:
        """A call argument: an expression, or an array view ``x[k:]`` (a pointer)."""
        if isinstance(a, ast.Subscript) and isinstance(a.slice, ast.Slice):
            sl = a.slice
            if sl.upper is not None or sl.step is not None or not isinstance(a.value, ast.Name):
                raise self.err(a, "only views 'x[k:]' may be passed on")
            base, t = self.expr(a.value)
            if t != PTR:
                raise self.err(a, "a view of a non-array")
            if sl.lower is None:
                return base, PTR
            off, to = self.expr(sl.lower)
            if to != INT:
                raise self.err(a, "a view offset that is not an integer")
            return f"{base} + {_paren(off)}", PTR
        return self.expr(a)

    def call(self, e, statement=False, targets=None):
        """(code, type) of a call; a tuple-valued call needs ``targets`` (its unpacking)."""
        if e.keywords:
            raise self.err(e, "keyword arguments")
        f = e.func
        args = [self.arg(a) for a in e.args]
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
            mod = self.global_(f.value.id, e)
            if mod is math and f.attr in _MATH_FUNCS:
                if len(args) != _MATH_FUNCS[f.attr]:
                    raise self.err(e, f"math.{f.attr} with {len(args)} arguments")
                for _, t in args:
                    if t not in (REAL, INT):
                        raise self.err(e, f"math.{f.attr} of a {t}")
                code = f"{self.tr.math_name(f.attr)}({', '.join(_strip(c) for c, _ in args)})"
                if f.attr == "floor":  # an integer in Python and in numba
                    return f"(int64_t){code}", INT
                return code, REAL
            if getattr(mod, "__name__", "") == "numpy" and f.attr == "uint64" and len(args) == 1:
                code, t = args[0]
                if t not in (INT, U64):
                    raise self.err(e, "np.uint64 of a non-integer")
                return f"(uint64_t){_paren(code)}", U64
            raise self.err(e, f"call of {ast.unparse(f)!r} is outside the subset")
        if not isinstance(f, ast.Name):
            raise self.err(e, "a call of an expression")
        if f.id in self.vars:
            raise self.err(e, f"a call of the local {f.id!r}")
        target = self.global_(f.id, e)
        if target is abs:
            (code, t), = args
            if t == REAL:
                return f"{self.tr.math_name('fabs')}({_strip(code)})", REAL
            raise self.err(e, "abs of a non-float")
        if target in (min, max):
            if len(args) < 2 or any(t not in (REAL, INT) for _, t in args):
                raise self.err(e, f"{f.id} takes two or more numbers here")
            fn = "ehss_max" if target is max else "ehss_min"
            acc, tacc = args[0]
            for code, t in args[1:]:
                if {tacc, t} != {REAL}:
                    raise self.err(e, f"{f.id} of integers")
                acc = f"{fn}({_strip(acc)}, {_strip(code)})"
            return acc, REAL
        if target is int:
            (code, t), = args
            return f"(int64_t){_paren(code)}", INT
        if target is float:
            (code, t), = args
            if t == U64:  # numba converts uint64 to float64 exactly as C does
                return f"({self.tr.real}){_paren(code)}", REAL
            return f"({self.tr.real}){_paren(code)}", REAL
        py = getattr(target, "py_func", target)
        if not isinstance(py, types.FunctionType) or not (
            py.__module__.startswith("ehss.") or py.__module__ == self.py.__module__
        ):
            raise self.err(e, f"call of {f.id!r}, which is not a function of the package")
        ptypes = [t for _, t in args]
        cname = self.tr.add(py, ptypes)
        for a, w in zip(e.args, self.tr.funcs[py].written, strict=True):
            if w:
                base = a.value if isinstance(a, ast.Subscript) else a
                if isinstance(base, ast.Name):
                    self.written.add(base.id)
        ret, n_ret = self.tr.signature(py)
        argcode = ", ".join(_strip(c) for c, _ in args)
        if n_ret:
            if targets is None or len(targets) != n_ret:
                raise self.err(e, f"{f.id} returns {n_ret} values; unpack them all")
            outs = []
            for tgt, t in zip(targets, ret, strict=True):
                if isinstance(tgt, ast.Name):
                    self.declare(tgt.id, t, e)
                    outs.append(f"&{self.rename[tgt.id]}")
                else:
                    lv, _ = self.lvalue(tgt, e)
                    outs.append(f"&{lv}")
            return f"{cname}({', '.join(filter(None, [argcode] + outs))})", list(ret)
        if targets is not None:
            raise self.err(e, f"{f.id} returns one value, unpacked into {len(targets)}")
        if ret in (None, "void") and not statement:
            raise self.err(e, f"{f.id} returns nothing; its value is used")
        return f"{cname}({argcode})", ret


def _target_name(t) -> str | None:
    if isinstance(t, ast.Name):
        return t.id
    if isinstance(t, ast.Subscript) and isinstance(t.value, ast.Name):
        return t.value.id
    return None


_NUMBER = re.compile(r"[0-9]+(\.[0-9]*)?(e[-+]?[0-9]+)?f?|0x[0-9a-f]+ULL")


def _paren(code: str) -> str:
    """``code`` in parentheses unless it is an atom (a name, a number, a call, a group)."""
    s = code.strip()
    if _atomic(s):
        return s
    return f"({s})"


def _atomic(s: str) -> bool:
    if s.startswith("(") and _closes_at_end(s):
        return True
    body = s.split(" /* ")[0] if s.endswith("*/") and s.count("/*") == 1 else s
    if _NUMBER.fullmatch(body) or body.replace("_", "").isalnum():
        return True
    # name(...) or name[...] as a whole
    head = body.split("(", 1)[0].split("[", 1)[0]
    if head and head.replace("_", "").isalnum() and (body.endswith(")") or body.endswith("]")):
        opener = body[len(head)]
        return _closes_at_end(body[len(head):], opener)
    return False


def _closes_at_end(s: str, opener: str = "(") -> bool:
    closer = ")" if opener == "(" else "]"
    depth = 0
    for i, c in enumerate(s):
        if c in "([":
            depth += 1
        elif c in ")]":
            depth -= 1
            if depth == 0:
                return i == len(s) - 1 and c == closer
    return False


def _strip(code: str) -> str:
    """Drop one pair of parentheses around a whole expression (statement context)."""
    s = code.strip()
    if s.startswith("(") and _closes_at_end(s) and not s.startswith("(int64_t)") and not \
            s.startswith("(uint64_t)") and not s.startswith("(double)") and not \
            s.startswith("(float)"):  # fmt: skip
        return s[1:-1]
    return s
