"""Exact LTLf / LDLf -> minimal DFA compiler (pure Python + numpy; no MONA, no lydia).

``compile_ltlf(formula, fluents)`` and ``compile_ldlf(formula, fluents)`` return the minimal
complete :class:`~rbil_jax.automata.dfa.DFA` over all ``2**k`` symbols of ``fluents`` (symbol
``s`` has fluent ``i`` true iff bit ``i`` of ``s`` is set), states in the canonical order of
:func:`~rbil_jax.automata.dfa.minimize` (initial state 0).

Syntax (flloat / ltlf2dfa style)
--------------------------------
Atoms are fluent names ``[a-z_][a-z0-9_]*`` (case-sensitive, keywords excluded) and must be in
``fluents``. Upper-case letters are reserved for temporal operators, which need no space
(``Fa & GFb`` is ``F a & G F b``).

LTLf, loosest to tightest (same levels and order as flloat's ``ltlf.lark``)::

    <->            equivalence, n-ary: a <-> b <-> c means "all equal" (flloat)
    ->             implication, left-associative: a -> b -> c = (a -> b) -> c (flloat)
    | ||           or
    & &&           and
    U              until, right-associative: a U b U c = a U (b U c)
    R              release, right-associative; binds tighter than U (a U b R c = a U (b R c))
    ! ~ X WX N F G unary prefix operators (N = WX, weak next), tightest
    true false last end ( ... )

LDLf, loosest to tightest (flloat's ``ldlf.lark``): ``<->``, ``->``, ``|``, ``&``, then the
prefix operators ``!``, ``<ρ>``, ``[ρ]``; atoms are ``tt ff true false last end`` and fluent
names (a bare propositional formula ``p`` as an LDLf formula means ``<p>tt``). Regular
expressions ``ρ``, loosest to tightest: ``+`` (choice), ``;`` (sequence), postfix ``*`` (star),
then a one-step propositional formula (``!red & !blue``, ``true``), a test ``φ?`` (postfix, as
in the paper) or ``?φ`` (prefix, as in flloat), or ``( ρ )``.

Semantics and the empty trace
-----------------------------
Standard finite-trace semantics (De Giacomo & Vardi, IJCAI 2013), evaluated at positions
``0 <= i <= n`` of a trace of length ``n`` (position ``n`` is the empty suffix). LDLf is defined on
the empty trace as in flloat: ``end`` (= ``[true]ff``) holds exactly at ``i = n``, ``tt`` always,
``<ρ>φ`` / ``[ρ]φ`` quantify over the positions ``j`` with ``(i, j)`` in the relation of ``ρ``
(a propositional step needs ``i < n``), negation is classical. So on the empty trace ``end``,
``tt``, every ``[ρ]φ`` with a step-first ``ρ`` hold, and ``p`` / ``<p>tt`` / ``true`` do not.

LTLf is translated to LDLf (De Giacomo & Vardi): ``p -> <p>tt``, ``X φ -> <true>(φ & !end)``,
``φ U ψ -> <(φ?; true)*>(ψ & !end)``, classical ``!``, ``WX φ = !X!φ``, ``φ R ψ = !(!φ U !ψ)``,
``F φ = true U φ``, ``G φ = !F!φ``, ``last = <true>end``, ``end = [true]ff``. On non-empty traces
this is exactly standard LTLf. **On the empty trace** atoms, ``true``, ``X``, ``U``, ``F`` and
``last`` are false; ``end``, ``WX``, ``R`` and ``G`` are true; ``!`` is classical (``!a`` is true).
(flloat's own LTLf evaluator makes negated literals false on the empty trace too, which is not
classical; on non-empty traces the two agree.)

Algorithm
---------
The formula is put in negation normal form, hash-consed to integer ids, and run through the
alternating automaton of De Giacomo & Vardi (``δ`` with the ``F_ψ`` / ``T_ψ`` markers for
stars). A DFA state is a positive Boolean combination of automaton states in a canonical DNF
(an antichain of sets of state ids), so the subset construction is finite. ``δ(q)`` is computed
once per automaton state for *all* symbols at once as a partition of the ``2**k`` symbols
(``int`` labels + one DNF per class, numpy), so no state does ``2**k`` Python work; the
reachable DFA is then minimised.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from rbil_jax.automata.dfa import DFA, MAX_FLUENTS, minimize

__all__ = [
    "compile_ldlf",
    "compile_ltlf",
    "ltlf_to_ldlf",
    "parse_ldlf",
    "parse_ltlf",
]

Ast = tuple  # formula / regex syntax trees are nested tuples, see parse_ltlf / parse_ldlf

#: the longest formula text read (characters)
MAX_FORMULA_LENGTH = 20_000
#: the deepest nesting read: parentheses, prefix operators (``!``, ``X``, ``F``, ``<ρ>``...),
#: right-nested ``U`` / ``R`` and regex groups each count one level
MAX_NESTING = 50
#: the most states the subset construction may reach, and the most table cells
#: (states x ``2**k`` symbols) it may hold, before a formula is refused as too large
MAX_COMPILE_STATES = 20_000
MAX_COMPILE_CELLS = 1 << 22

# --------------------------------------------------------------------------------------------
# tokenizer
# --------------------------------------------------------------------------------------------

_LTLF_KEYWORDS = frozenset({"true", "false", "last", "end"})
_LDLF_KEYWORDS = frozenset({"true", "false", "tt", "ff", "last", "end"})
_SYMBOLS = ("<->", "->", "&&", "||", "&", "|", "!", "~", "(", ")",
            "<", ">", "[", "]", ";", "+", "*", "?")
_UPPER_OPS = ("WX", "X", "N", "U", "R", "F", "G")
_UNARY_LTL = {"!": "not", "~": "not", "X": "X", "WX": "WX", "N": "WX", "F": "F", "G": "G"}


def _tokenize(text: str, keywords: frozenset[str], logic: str) -> list[tuple[str, str, int]]:
    """``[(kind, text, position)]`` with kinds ``id``, ``kw``, ``op``; ends with ``eof``."""
    toks = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
            continue
        if c.islower() or c == "_":
            j = i + 1
            while j < n and (text[j].islower() or text[j].isdigit() or text[j] == "_"):
                j += 1
            word = text[i:j]
            toks.append(("kw" if word in keywords else "id", word, i))
            i = j
            continue
        if c.isupper():
            for op in _UPPER_OPS:
                if text.startswith(op, i):
                    toks.append(("op", op, i))
                    i += len(op)
                    break
            else:
                raise ValueError(
                    f"{logic} syntax error at position {i}: unexpected character {c!r} "
                    f"(upper-case letters are reserved for the operators {', '.join(_UPPER_OPS)}"
                    f"; atoms are lower-case)"
                )
            continue
        for sym in _SYMBOLS:
            if text.startswith(sym, i):
                toks.append(("op", sym, i))
                i += len(sym)
                break
        else:
            raise ValueError(f"{logic} syntax error at position {i}: unexpected character {c!r}")
    toks.append(("eof", "", n))
    return toks


class _Fatal(ValueError):
    """An error no alternative parse can avoid (unknown atom): never backtracked over."""


# --------------------------------------------------------------------------------------------
# parser (recursive descent)
# --------------------------------------------------------------------------------------------

_PROPOSITIONAL = frozenset({"atom", "true", "false", "not", "and", "or", "imp", "iff"})


def _is_propositional(ast: Ast) -> bool:
    if ast[0] not in _PROPOSITIONAL:
        return False
    if ast[0] == "not":
        return _is_propositional(ast[1])
    if ast[0] in ("and", "or", "imp", "iff"):
        return all(_is_propositional(a) for a in ast[1])
    return True


class _Parser:
    def __init__(self, text: str, fluents: Sequence[str], logic: str):
        self.text = text
        self.logic = logic
        keywords = _LTLF_KEYWORDS if logic == "LTLf" else _LDLF_KEYWORDS
        self.toks = _tokenize(text, keywords, logic)
        self.i = 0
        self.fluents = tuple(fluents)
        self.memo: dict[int, Any] = {}
        self.depth = 0

    @contextlib.contextmanager
    def level(self):
        """The body one nesting level deeper (the generator's frame is not on the stack while
        the body runs, so this costs no recursion depth).

        Raises:
          ValueError: deeper than :data:`MAX_NESTING`.
        """
        if self.depth >= MAX_NESTING:
            raise self.too_deep()
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1

    def too_deep(self) -> ValueError:
        return _Fatal(f"{self.logic}: the formula nests deeper than {MAX_NESTING} levels "
                      f"(parentheses, prefix operators, U / R chains, stars) at position "
                      f"{self.peek()[2]}")

    # ---------------------------------------------------------------- helpers
    def peek(self) -> tuple[str, str, int]:
        return self.toks[self.i]

    def at(self, *ops: str) -> bool:
        kind, text, _ = self.toks[self.i]
        return kind == "op" and text in ops

    def error(self, expected: str, tok: tuple[str, str, int] | None = None) -> ValueError:
        kind, text, pos = tok or self.peek()
        got = "end of formula" if kind == "eof" else f"token {text!r}"
        return ValueError(
            f"{self.logic} syntax error at position {pos}: unexpected {got}; expected {expected}"
        )

    def expect(self, op: str) -> None:
        if not self.at(op):
            raise self.error(repr(op))
        self.i += 1

    def atom(self, tok: tuple[str, str, int]) -> Ast:
        _, name, pos = tok
        if name not in self.fluents:
            raise _Fatal(
                f"{self.logic}: unknown atom {name!r} at position {pos}; "
                f"known fluents: {self.fluents}"
            )
        return ("atom", name)

    def binary_chain(self, sub, ops: tuple[str, ...], tag: str) -> Ast:
        items = [sub()]
        while self.at(*ops):
            self.i += 1
            items.append(sub())
        return items[0] if len(items) == 1 else (tag, tuple(items))

    def parse(self) -> Ast:
        ast = self.formula()
        if self.peek()[0] != "eof":
            raise self.error("an operator or the end of the formula")
        return ast

    # ---------------------------------------------------------------- formulas (both logics)
    def formula(self) -> Ast:
        return self.binary_chain(self.implication, ("<->",), "iff")

    def implication(self) -> Ast:
        return self.binary_chain(self.disjunction, ("->",), "imp")

    def disjunction(self) -> Ast:
        return self.binary_chain(self.conjunction, ("|", "||"), "or")

    def conjunction(self) -> Ast:
        sub = self.until if self.logic == "LTLf" else self.unary_ldlf
        return self.binary_chain(sub, ("&", "&&"), "and")

    # ---------------------------------------------------------------- LTLf
    def until(self) -> Ast:
        left = self.release()
        if self.at("U"):
            self.i += 1
            with self.level():
                return ("U", left, self.until())
        return left

    def release(self) -> Ast:
        left = self.unary_ltlf()
        if self.at("R"):
            self.i += 1
            with self.level():
                return ("R", left, self.release())
        return left

    def unary_ltlf(self) -> Ast:
        kind, text, _ = self.peek()
        if kind == "op" and text in _UNARY_LTL:
            self.i += 1
            with self.level():
                return (_UNARY_LTL[text], self.unary_ltlf())
        return self.primary()

    def primary(self) -> Ast:
        tok = self.peek()
        kind, text, _ = tok
        if kind == "op" and text == "(":
            self.i += 1
            with self.level():
                ast = self.formula()
            self.expect(")")
            return ast
        if kind == "kw":
            self.i += 1
            return (text,)
        if kind == "id":
            self.i += 1
            return self.atom(tok)
        raise self.error("a formula")

    # ---------------------------------------------------------------- LDLf
    def unary_ldlf(self) -> Ast:
        if not self.at("!", "~", "<", "["):
            return self.primary()
        with self.level():
            return self._modal()

    def _modal(self) -> Ast:
        if self.at("!", "~"):
            self.i += 1
            return ("not", self.unary_ldlf())
        close, tag = (">", "dia") if self.at("<") else ("]", "box")
        self.i += 1
        rx = self.regex()
        self.expect(close)
        return (tag, rx, self.unary_ldlf())

    def regex(self) -> Ast:
        return self.binary_chain(self.sequence, ("+",), "alt")

    def sequence(self) -> Ast:
        return self.binary_chain(self.starred, (";",), "seq")

    def starred(self) -> Ast:
        rx = self.regex_unit()
        stars = 0
        while self.at("*"):
            stars += 1
            if self.depth + stars > MAX_NESTING:  # each star nests the syntax tree
                raise self.too_deep()
            self.i += 1
            rx = ("star", rx)
        return rx

    def _formula_at(self, start: int) -> tuple[Ast, int]:
        """Memoised formula parse from token ``start`` (keeps regex backtracking linear)."""
        if start not in self.memo:
            self.i = start
            try:
                self.memo[start] = (self.formula(), self.i)
            except _Fatal:
                raise
            except ValueError as e:
                self.memo[start] = e
        res = self.memo[start]
        if isinstance(res, ValueError):
            raise res
        return res

    def regex_unit(self) -> Ast:
        with self.level():
            return self._regex_unit()

    def _regex_unit(self) -> Ast:
        start = self.i
        if self.at("?"):  # flloat's prefix test ?φ
            self.i += 1
            return ("test", self.formula())
        try:
            ast, end = self._formula_at(start)
        except _Fatal:
            raise
        except ValueError as formula_error:
            if self.toks[start][:2] != ("op", "("):
                raise
            self.i = start + 1
            try:
                rx = self.regex()
                self.expect(")")
            except _Fatal:
                raise
            except ValueError as group_error:
                raise _further(formula_error, group_error) from None
            return rx
        self.i = end
        if self.at("?"):
            self.i += 1
            return ("test", ast)
        if _is_propositional(ast):
            return ("prop", ast)
        # maybe a parenthesised regex that also parses as a formula, e.g. (<a>tt?)
        if self.toks[start][:2] == ("op", "("):
            self.i = start + 1
            try:
                rx = self.regex()
                self.expect(")")
                return rx
            except _Fatal:
                raise
            except ValueError:
                self.i = end
        raise self.error(
            "'?' (a non-propositional formula in a regular expression must be a test φ?)"
        )


def _further(a: ValueError, b: ValueError) -> ValueError:
    """Of two syntax errors, the one further into the text (standard error heuristic)."""

    def pos(e: ValueError) -> int:
        msg = str(e)
        try:
            return int(msg.split("position ", 1)[1].split(":", 1)[0])
        except (IndexError, ValueError):
            return -1

    return a if pos(a) > pos(b) else b


def _check_fluents(fluents: Sequence[str]) -> tuple[str, ...]:
    """``fluents`` as a tuple of at most :data:`~rbil_jax.automata.dfa.MAX_FLUENTS` distinct
    non-empty names.

    Raises:
      ValueError: a string or a non-iterable, a bad or repeated name, too many names.
    """
    if isinstance(fluents, str | bytes) or not isinstance(fluents, Iterable):
        raise ValueError(f"fluents must be a sequence of names, got {type(fluents).__name__} "
                         f"{str(fluents)[:80]!r}")
    fl = tuple(fluents)
    if len(fl) > MAX_FLUENTS:
        raise ValueError(f"{len(fl)} fluents: a DFA's table has 2**k columns, at most "
                         f"{MAX_FLUENTS} fluents are supported")
    if any(not isinstance(f, str) or not f for f in fl):
        raise ValueError(f"fluent names must be non-empty strings, got {fl}")
    if len(set(fl)) != len(fl):
        raise ValueError(f"duplicate fluent names in {fl}")
    return fl


def _parse(formula: Any, fluents: Sequence[str], logic: str) -> Ast:
    if not isinstance(formula, str):
        raise ValueError(f"formula must be a string, got {type(formula).__name__}")
    if len(formula) > MAX_FORMULA_LENGTH:
        raise ValueError(f"{logic} formula of {len(formula)} characters: at most "
                         f"{MAX_FORMULA_LENGTH} are read")
    try:
        return _Parser(formula, _check_fluents(fluents), logic).parse()
    except RecursionError:  # a guard only: MAX_NESTING stops deep formulas before
        raise ValueError(f"{logic} formula nests too deeply for this stack") from None


def parse_ltlf(formula: str, fluents: Sequence[str]) -> Ast:
    """Parse an LTLf formula into a syntax tree of nested tuples.

    Nodes: ``("atom", name)``, ``("true",)``, ``("false",)``, ``("last",)``, ``("end",)``,
    ``("not", f)``, ``("X"|"WX"|"F"|"G", f)``, ``("U"|"R", f, g)``,
    ``("and"|"or"|"imp"|"iff", (f1, f2, ...))`` (n-ary, in source order).

    Raises:
      ValueError: syntax error or unknown atom (the message has the character offset and the
        offending token), a formula longer than :data:`MAX_FORMULA_LENGTH` characters or
        nesting deeper than :data:`MAX_NESTING` levels, bad ``fluents`` (more than
        :data:`~rbil_jax.automata.dfa.MAX_FLUENTS`, a non-sequence).
    """
    return _parse(formula, fluents, "LTLf")


def parse_ldlf(formula: str, fluents: Sequence[str]) -> Ast:
    """Parse an LDLf formula into a syntax tree of nested tuples.

    Formula nodes: ``("tt",)``, ``("ff",)``, ``("true",)``, ``("false",)``, ``("atom", name)``
    (as formulas these three mean ``<p>tt``), ``("end",)``, ``("last",)``, ``("not", f)``,
    ``("and"|"or"|"imp"|"iff", (f, ...))``, ``("dia"|"box", regex, f)``. Regex nodes:
    ``("prop", propositional_formula)``, ``("test", f)``, ``("seq"|"alt", (r, ...))``,
    ``("star", r)``.

    Raises:
      ValueError: syntax error or unknown atom (message has the position and token), or a
        formula or ``fluents`` beyond the limits of :func:`parse_ltlf`.
    """
    return _parse(formula, fluents, "LDLf")


# --------------------------------------------------------------------------------------------
# LTLf -> LDLf (De Giacomo & Vardi 2013)
# --------------------------------------------------------------------------------------------

_TRUE_STEP = ("prop", ("true",))
_END = ("box", _TRUE_STEP, ("ff",))
_NOT_END = ("dia", _TRUE_STEP, ("tt",))


def ltlf_to_ldlf(ast: Ast) -> Ast:
    """Translate an LTLf syntax tree (:func:`parse_ltlf`) into an equivalent LDLf one."""
    tag = ast[0]
    if tag in ("atom", "true", "false"):
        return ("dia", ("prop", ast), ("tt",))
    if tag == "end":
        return _END
    if tag == "last":
        return ("dia", _TRUE_STEP, _END)
    if tag == "not":
        return ("not", ltlf_to_ldlf(ast[1]))
    if tag in ("and", "or", "imp", "iff"):
        return (tag, tuple(ltlf_to_ldlf(a) for a in ast[1]))
    if tag == "X":
        return ("dia", _TRUE_STEP, ("and", (ltlf_to_ldlf(ast[1]), _NOT_END)))
    if tag == "WX":
        return ("box", _TRUE_STEP, ("or", (ltlf_to_ldlf(ast[1]), _END)))
    if tag == "F":
        return ("dia", ("star", _TRUE_STEP), ("and", (ltlf_to_ldlf(ast[1]), _NOT_END)))
    if tag == "G":
        return ("box", ("star", _TRUE_STEP), ("or", (ltlf_to_ldlf(ast[1]), _END)))
    if tag == "U":
        a, b = ltlf_to_ldlf(ast[1]), ltlf_to_ldlf(ast[2])
        return ("dia", ("star", ("seq", (("test", a), _TRUE_STEP))), ("and", (b, _NOT_END)))
    if tag == "R":  # !(!a U !b) = [(!a?; true)*](b | end)
        a, b = ltlf_to_ldlf(ast[1]), ltlf_to_ldlf(ast[2])
        return ("box", ("star", ("seq", (("test", ("not", a)), _TRUE_STEP))), ("or", (b, _END)))
    raise ValueError(f"not an LTLf syntax tree node: {tag!r}")


# --------------------------------------------------------------------------------------------
# compiler: NNF, hash-consing, alternating automaton, subset construction
# --------------------------------------------------------------------------------------------

_DNF_TRUE: frozenset = frozenset([frozenset()])
_DNF_FALSE: frozenset = frozenset()


def _minimal(clauses) -> frozenset:
    """Antichain: drop clauses that are supersets of another (absorption)."""
    keep: list[frozenset] = []
    for c in sorted(set(clauses), key=len):
        if not any(k <= c for k in keep):
            keep.append(c)
    return frozenset(keep)


def _dnf_or(a: frozenset, b: frozenset) -> frozenset:
    if not a or b == _DNF_TRUE:
        return b
    if not b or a == _DNF_TRUE:
        return a
    return _minimal(a | b)


def _dnf_and(a: frozenset, b: frozenset) -> frozenset:
    if not a or not b:
        return _DNF_FALSE
    if a == _DNF_TRUE:
        return b
    if b == _DNF_TRUE:
        return a
    return _minimal(x | y for x in a for y in b)


Partition = tuple  # (labels: int64[2**k] | None (constant), values: tuple[DNF, ...])


class _Compiler:
    """Per-call state: interned NNF formulas/regexes, propositional masks, memo tables."""

    def __init__(self, fluents: tuple[str, ...]):
        self.fluents = fluents
        self.n_sym = 1 << len(fluents)
        syms = np.arange(self.n_sym)
        self.atom_masks = {f: ((syms >> i) & 1).astype(bool) for i, f in enumerate(fluents)}
        self.nodes: list[tuple] = []
        self.node_id: dict[tuple, int] = {}
        self.rx_id: dict[tuple, int] = {}
        self.rx_nodes: list[tuple] = []
        self.masks: list[np.ndarray] = []
        self.mask_id: dict[bytes, int] = {}
        self.nnf_memo: dict[tuple, int] = {}
        self.delta_memo: dict[int, Partition] = {}
        self.eps_memo: dict[int, bool] = {}
        self.strip_memo: dict[int, int] = {}
        self.dnf_memo: dict[int, frozenset] = {}
        self.and_memo: dict[tuple[frozenset, frozenset], frozenset] = {}
        self.or_memo: dict[tuple[frozenset, frozenset], frozenset] = {}
        self.TT = self.node(("tt",))
        self.FF = self.node(("ff",))

    # ---------------------------------------------------------------- interning
    def node(self, t: tuple) -> int:
        i = self.node_id.get(t)
        if i is None:
            i = self.node_id[t] = len(self.nodes)
            self.nodes.append(t)
        return i

    def rx(self, t: tuple) -> int:
        i = self.rx_id.get(t)
        if i is None:
            i = self.rx_id[t] = len(self.rx_nodes)
            self.rx_nodes.append(t)
        return i

    def mk_junction(self, tag: str, ids) -> int:
        unit, zero = (self.TT, self.FF) if tag == "and" else (self.FF, self.TT)
        flat: set[int] = set()
        for i in ids:
            t = self.nodes[i]
            if i == zero:
                return zero
            if i == unit:
                continue
            if t[0] == tag:
                flat |= t[1]
            else:
                flat.add(i)
        if not flat:
            return unit
        if len(flat) == 1:
            return next(iter(flat))
        return self.node((tag, frozenset(flat)))

    def mk_modal(self, tag: str, r: int, f: int) -> int:
        rt = self.rx_nodes[r]
        if rt[0] == "p" and not self.masks[rt[1]].any():  # a step on no symbol
            return self.FF if tag == "dia" else self.TT
        if tag == "dia" and f == self.FF:
            return self.FF
        if tag == "box" and f == self.TT:
            return self.TT
        return self.node((tag, r, f))

    def prop(self, mask: np.ndarray) -> int:
        key = mask.tobytes()
        i = self.mask_id.get(key)
        if i is None:
            i = self.mask_id[key] = len(self.masks)
            self.masks.append(mask)
        return self.rx(("p", i))

    # ---------------------------------------------------------------- syntax tree -> NNF
    def mask_of(self, ast: Ast) -> np.ndarray:
        tag = ast[0]
        if tag == "atom":
            return self.atom_masks[ast[1]]
        if tag == "true":
            return np.ones(self.n_sym, bool)
        if tag == "false":
            return np.zeros(self.n_sym, bool)
        if tag == "not":
            return ~self.mask_of(ast[1])
        parts = [self.mask_of(a) for a in ast[1]]
        if tag == "and":
            return np.logical_and.reduce(parts)
        if tag == "or":
            return np.logical_or.reduce(parts)
        if tag == "imp":
            acc = parts[0]
            for p in parts[1:]:
                acc = ~acc | p
            return acc
        if tag == "iff":
            return np.logical_and.reduce(parts) | ~np.logical_or.reduce(parts)
        raise ValueError(f"not a propositional node: {tag!r}")

    def regex(self, ast: Ast) -> int:
        tag = ast[0]
        if tag == "prop":
            return self.prop(self.mask_of(ast[1]))
        if tag == "test":
            return self.rx(("test", self.nnf(ast[1], False), self.nnf(ast[1], True)))
        if tag == "star":
            return self.rx(("star", self.regex(ast[1])))
        if tag in ("seq", "alt"):
            ids = [self.regex(a) for a in ast[1]]
            acc = ids[-1]
            for r in reversed(ids[:-1]):
                acc = self.rx((tag, r, acc))
            return acc
        raise ValueError(f"not a regex node: {tag!r}")

    def nnf(self, ast: Ast, neg: bool) -> int:
        key = (ast, neg)
        hit = self.nnf_memo.get(key)
        if hit is not None:
            return hit
        tag = ast[0]
        if tag == "tt":
            res = self.FF if neg else self.TT
        elif tag == "ff":
            res = self.TT if neg else self.FF
        elif tag in ("atom", "true", "false"):
            res = self.nnf(("dia", ("prop", ast), ("tt",)), neg)
        elif tag == "end":
            res = self.nnf(_END, neg)
        elif tag == "last":
            res = self.nnf(("dia", _TRUE_STEP, _END), neg)
        elif tag == "not":
            res = self.nnf(ast[1], not neg)
        elif tag in ("and", "or"):
            junction = tag if not neg else ("or" if tag == "and" else "and")
            res = self.mk_junction(junction, [self.nnf(a, neg) for a in ast[1]])
        elif tag == "imp":
            acc = ast[1][0]
            for b in ast[1][1:]:
                acc = ("or", (("not", acc), b))
            res = self.nnf(acc, neg)
        elif tag == "iff":
            fs = ast[1]
            res = self.nnf(("or", (("and", fs), ("and", tuple(("not", f) for f in fs)))), neg)
        elif tag in ("dia", "box"):
            modal = tag if not neg else ("box" if tag == "dia" else "dia")
            res = self.mk_modal(modal, self.regex(ast[1]), self.nnf(ast[2], neg))
        elif tag in ("X", "WX", "U", "R", "F", "G"):
            res = self.nnf(ltlf_to_ldlf(ast), neg)
        else:
            raise ValueError(f"not an LDLf syntax tree node: {tag!r}")
        self.nnf_memo[key] = res
        return res

    # ---------------------------------------------------------------- the alternating automaton
    def strip(self, f: int) -> int:
        """E(φ): the formula with the star markers F_ψ / T_ψ replaced by ψ."""
        hit = self.strip_memo.get(f)
        if hit is not None:
            return hit
        t = self.nodes[f]
        tag = t[0]
        if tag in ("tt", "ff"):
            res = f
        elif tag in ("and", "or"):
            res = self.mk_junction(tag, [self.strip(g) for g in t[1]])
        elif tag in ("dia", "box"):
            res = self.mk_modal(tag, t[1], self.strip(t[2]))
        else:  # marker
            res = self.strip(t[1])
        self.strip_memo[f] = res
        return res

    def dnf_of(self, f: int) -> frozenset:
        """A formula as a DFA-state DNF over automaton states (and/or split into clauses)."""
        hit = self.dnf_memo.get(f)
        if hit is not None:
            return hit
        t = self.nodes[f]
        if t[0] == "tt":
            res = _DNF_TRUE
        elif t[0] == "ff":
            res = _DNF_FALSE
        elif t[0] in ("and", "or"):
            op = _dnf_and if t[0] == "and" else _dnf_or
            res = _DNF_TRUE if t[0] == "and" else _DNF_FALSE
            for g in sorted(t[1]):
                res = op(res, self.dnf_of(g))
        else:
            res = frozenset([frozenset([f])])
        self.dnf_memo[f] = res
        return res

    def combine(self, p: Partition, q: Partition, conj: bool) -> Partition:
        memo = self.and_memo if conj else self.or_memo
        base = _dnf_and if conj else _dnf_or

        def op(a: frozenset, b: frozenset) -> frozenset:
            key = (a, b)
            res = memo.get(key)
            if res is None:
                res = memo[key] = base(a, b)
            return res

        lp, vp = p
        lq, vq = q
        if lp is None:
            if vp[0] == (_DNF_FALSE if conj else _DNF_TRUE):
                return p
            if vp[0] == (_DNF_TRUE if conj else _DNF_FALSE):
                return q
        if lq is None:
            if vq[0] == (_DNF_FALSE if conj else _DNF_TRUE):
                return q
            if vq[0] == (_DNF_TRUE if conj else _DNF_FALSE):
                return p
        if lp is None and lq is None:
            return (None, (op(vp[0], vq[0]),))
        if lp is None:
            return self.canon(lq, [op(vp[0], b) for b in vq])
        if lq is None:
            return self.canon(lp, [op(a, vq[0]) for a in vp])
        m = len(vq)
        uniq, inv = np.unique(lp * m + lq, return_inverse=True)
        vals = [op(vp[u // m], vq[u % m]) for u in uniq.tolist()]
        return self.canon(inv.reshape(-1), vals)

    @staticmethod
    def canon(labels: np.ndarray, vals: list) -> Partition:
        index: dict[frozenset, int] = {}
        remap = [index.setdefault(v, len(index)) for v in vals]
        if len(index) == 1:
            return (None, (vals[0],))
        if len(index) < len(vals) or remap != list(range(len(vals))):
            labels = np.asarray(remap, dtype=np.int64)[labels]
        return (labels, tuple(index))

    def step_partition(self, mask: np.ndarray, hit: frozenset, miss: frozenset) -> Partition:
        if hit == miss:
            return (None, (hit,))
        if mask.all():
            return (None, (hit,))
        if not mask.any():
            return (None, (miss,))
        return (mask.astype(np.int64), (miss, hit))

    def delta(self, f: int) -> Partition:
        """δ(f, ·) for all symbols: a partition of the symbols, one successor DNF per class."""
        hit = self.delta_memo.get(f)
        if hit is not None:
            return hit
        t = self.nodes[f]
        tag = t[0]
        if tag == "tt":
            res = (None, (_DNF_TRUE,))
        elif tag == "ff":
            res = (None, (_DNF_FALSE,))
        elif tag in ("and", "or"):
            parts = [self.delta(g) for g in sorted(t[1])]
            res = parts[0]
            for p in parts[1:]:
                res = self.combine(res, p, tag == "and")
        elif tag == "fm":
            res = (None, (_DNF_FALSE,))
        elif tag == "tm":
            res = (None, (_DNF_TRUE,))
        else:
            res = self.delta_modal(tag, t[1], t[2], f)
        self.delta_memo[f] = res
        return res

    def delta_modal(self, tag: str, r: int, phi: int, self_id: int) -> Partition:
        rt = self.rx_nodes[r]
        dia = tag == "dia"
        kind = rt[0]
        if kind == "p":
            nxt = self.dnf_of(self.strip(phi))
            other = _DNF_FALSE if dia else _DNF_TRUE
            return self.step_partition(self.masks[rt[1]], nxt, other)
        if kind == "test":
            if dia:  # <ψ?>φ = ψ & φ
                return self.combine(self.delta(rt[1]), self.delta(phi), True)
            return self.combine(self.delta(rt[2]), self.delta(phi), False)  # [ψ?]φ = !ψ | φ
        if kind == "alt":
            a = self.delta(self.mk_modal(tag, rt[1], phi))
            b = self.delta(self.mk_modal(tag, rt[2], phi))
            return self.combine(a, b, not dia)
        if kind == "seq":
            return self.delta(self.mk_modal(tag, rt[1], self.mk_modal(tag, rt[2], phi)))
        if kind == "star":  # <ρ*>φ = φ | <ρ>F_<ρ*>φ ;  [ρ*]φ = φ & [ρ]T_[ρ*]φ
            marker = self.node(("fm" if dia else "tm", self_id))
            unrolled = self.delta(self.mk_modal(tag, rt[1], marker))
            return self.combine(self.delta(phi), unrolled, not dia)
        raise AssertionError(kind)

    def eps(self, f: int) -> bool:
        """δ(f, ε): whether f holds on the empty (remaining) trace."""
        hit = self.eps_memo.get(f)
        if hit is not None:
            return hit
        t = self.nodes[f]
        tag = t[0]
        if tag in ("tt", "tm"):
            res = True
        elif tag in ("ff", "fm"):
            res = False
        elif tag == "and":
            res = all(self.eps(g) for g in t[1])
        elif tag == "or":
            res = any(self.eps(g) for g in t[1])
        else:
            dia = tag == "dia"
            rt = self.rx_nodes[t[1]]
            phi = t[2]
            kind = rt[0]
            if kind == "p":
                res = not dia
            elif kind == "test":
                res = (self.eps(rt[1]) and self.eps(phi)) if dia else (
                    self.eps(rt[2]) or self.eps(phi))
            elif kind == "alt":
                a = self.eps(self.mk_modal(tag, rt[1], phi))
                b = self.eps(self.mk_modal(tag, rt[2], phi))
                res = (a or b) if dia else (a and b)
            elif kind == "seq":
                res = self.eps(self.mk_modal(tag, rt[1], self.mk_modal(tag, rt[2], phi)))
            else:  # star
                marker = self.node(("fm" if dia else "tm", f))
                unrolled = self.eps(self.mk_modal(tag, rt[1], marker))
                res = (self.eps(phi) or unrolled) if dia else (self.eps(phi) and unrolled)
        self.eps_memo[f] = res
        return res

    # ---------------------------------------------------------------- subset construction
    def build(self, root: int) -> DFA:
        start = self.dnf_of(root)
        index = {start: 0}
        states = [start]
        rows: list[np.ndarray] = []
        accepting: list[bool] = []
        i = 0
        while i < len(states):
            s = states[i]
            accepting.append(any(all(self.eps(q) for q in c) for c in s))
            part: Partition = (None, (_DNF_FALSE,))
            for clause in s:
                cp: Partition = (None, (_DNF_TRUE,))
                for q in sorted(clause):
                    cp = self.combine(cp, self.delta(q), True)
                part = self.combine(part, cp, False)
            labels, vals = part
            ids = []
            for v in vals:
                j = index.get(v)
                if j is None:
                    j = index[v] = len(states)
                    states.append(v)
                ids.append(j)
            _check_size(len(states), self.n_sym)
            if labels is None:
                rows.append(np.full(self.n_sym, ids[0], dtype=np.int64))
            else:
                rows.append(np.asarray(ids, dtype=np.int64)[labels])
            i += 1
        raw = DFA.create(np.stack(rows), np.array(accepting, bool), 0, self.fluents)
        return minimize(raw)


def _check_size(n_states: int, n_symbols: int) -> None:
    if n_states > MAX_COMPILE_STATES or n_states * n_symbols > MAX_COMPILE_CELLS:
        raise ValueError(f"the formula's automaton grows past {n_states} states over "
                         f"{n_symbols} symbols (limits: {MAX_COMPILE_STATES} states, "
                         f"{MAX_COMPILE_CELLS} table cells); simplify the formula")


def _compile(ast: Ast, fluents: tuple[str, ...]) -> DFA:
    c = _Compiler(fluents)
    try:
        return c.build(c.nnf(ast, False))
    except RecursionError:  # a guard only: MAX_NESTING bounds the syntax tree's depth
        raise ValueError("the formula nests too deeply for this stack") from None


def compile_ltlf(formula: str, fluents: Sequence[str]) -> DFA:
    """The minimal complete DFA of an LTLf formula over the symbols of ``fluents``.

    Args:
      formula: LTLf text (see the module docstring for the syntax), e.g. ``"F(a & X b)"``.
      fluents: the ordered fluent names; fluent ``i`` is bit ``i`` of a symbol.

    Returns:
      A :class:`DFA` with ``transitions: int32[Q, 2**k]``, ``accepting: bool[Q]``, initial state
      0, states in canonical (BFS) order; it accepts exactly the traces that satisfy the formula
      (the empty trace by the convention in the module docstring).

    Raises:
      ValueError: syntax error or unknown atom (with the character offset and token), bad
        ``fluents``, a formula beyond the limits of :func:`parse_ltlf`, or one whose automaton
        grows past :data:`MAX_COMPILE_STATES` states or :data:`MAX_COMPILE_CELLS` cells.
    """
    fl = _check_fluents(fluents)
    return _compile(parse_ltlf(formula, fl), fl)


def compile_ldlf(formula: str, fluents: Sequence[str]) -> DFA:
    """The minimal complete DFA of an LDLf formula over the symbols of ``fluents``.

    Args:
      formula: LDLf text, e.g. ``"<(!a)*; a; true*; b>tt"`` (syntax in the module docstring).
      fluents: the ordered fluent names; fluent ``i`` is bit ``i`` of a symbol.

    Returns:
      The minimal complete :class:`DFA` (``int32[Q, 2**k]`` table, canonical state order).

    Raises:
      ValueError: syntax error or unknown atom (with the character offset and token), bad
        ``fluents``, a formula beyond the limits of :func:`parse_ltlf`, or one whose automaton
        grows past :data:`MAX_COMPILE_STATES` states or :data:`MAX_COMPILE_CELLS` cells.
    """
    fl = _check_fluents(fluents)
    return _compile(parse_ldlf(formula, fl), fl)
