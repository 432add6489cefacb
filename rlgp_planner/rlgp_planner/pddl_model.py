"""Symbolic level of R-LGP (paper Alg. 1, level 1): PDDL domain and problem, grounding and kinematic switches.

A small parser for the STRIPS subset the planner needs (:strips, :typing, :negative-preconditions). It is our own
so that every error can name the file, the line and what would be valid. Keywords are case-insensitive; names are
case-sensitive, so world body names come back from a plan unchanged. Containers may have a capacity
(Problem.capacities): an action that puts an object on or in a full one is not applicable.

A ground atom is a tuple ("on", "box1", "tray_red"); a symbolic `State` is a frozenset of ground atoms.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Literal, Mapping, Sequence

from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.input_files import read_text

Atom = tuple[str, ...]
State = frozenset[Atom]

SUPPORTED_REQUIREMENTS = (":strips", ":typing", ":negative-preconditions")
ROOT_TYPE = "object"

CONTAINMENT = ("on", "in")  # predicates (object, container) a capacity counts

SwitchKind = Literal["grasp", "place", "drop", "grasp_knob", "open_drawer", "close_drawer"]


@dataclass(frozen=True)
class Switch:
    """Geometric meaning of an action (an LGP kinematic switch).

    `object` is the body whose attachment changes; `target` is the body it ends up on or in, None when the
    switch attaches it to the gripper or moves it in place (a drawer that opens).
    """

    kind: SwitchKind
    object: str
    target: str | None


@dataclass(frozen=True)
class _SwitchRule:
    kind: SwitchKind
    object_parameter: int
    target_parameter: int | None


# The one table from action names to switches; parameter positions refer to the action's :parameters.
SWITCH_OF_ACTION: Mapping[str, _SwitchRule] = {
    "pick": _SwitchRule("grasp", 0, None),
    "place": _SwitchRule("place", 0, 1),
    "drop": _SwitchRule("drop", 0, 1),
    "take_knob": _SwitchRule("grasp_knob", 0, None),
    "open_drawer": _SwitchRule("open_drawer", 0, None),
    "close_drawer": _SwitchRule("close_drawer", 0, None),
}


# ----------------------------------------------------------------------------------------------- s-expressions


@dataclass(frozen=True)
class _Symbol:
    text: str
    line: int


@dataclass(frozen=True)
class _List:
    items: tuple["_Symbol | _List", ...]
    line: int


_Expr = _Symbol | _List
_TOKEN = re.compile(r"\s+|;[^\n]*|\(|\)|[^\s();]+")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*\Z")
_VARIABLE = re.compile(r"\?[A-Za-z][A-Za-z0-9_\-]*\Z")


_SECTION_KEYWORDS = frozenset(
    {":requirements", ":types", ":predicates", ":action", ":domain", ":objects", ":init", ":goal"}
)
_ACTION_PART_KEYWORDS = frozenset({":parameters", ":precondition", ":effect"})


def _read_sexpr(text: str, source: str) -> _List:
    stack: list[tuple[int, list[_Expr]]] = []
    top: list[_Expr] = []
    # A keyword at the wrong depth shows where a ')' is missing or extra; parentheses alone cannot tell.
    misplaced: tuple[str, int, int | None] | None = None  # keyword, its line, line of the list it sits in
    line = 1
    for match in _TOKEN.finditer(text):
        token = match.group()
        if token[0].isspace():
            line += token.count("\n")
            continue
        if token[0] == ";":
            continue
        if token == "(":
            stack.append((line, []))
            continue
        if token == ")":
            if not stack:
                hint = (
                    f"; {misplaced[0]} at line {misplaced[1]} is outside its list, so a ')' before it closes too early"
                    if misplaced
                    else ""
                )
                raise ConfigError(f"{source}:{line}: unexpected ')' without a matching '('{hint}")
            opened_at, items = stack.pop()
            expr: _Expr = _List(tuple(items), opened_at)
        else:
            expr = _Symbol(token, line)
            keyword = token.lower()
            if (
                misplaced is None
                and keyword in _ACTION_PART_KEYWORDS
                and not (stack and stack[-1][1] and _keyword(stack[-1][1][0]) == ":action")
            ):
                misplaced = (keyword, line, stack[-1][0] if stack else None)
            elif misplaced is None and keyword in _SECTION_KEYWORDS and stack and not stack[-1][1] and len(stack) != 2:
                misplaced = (keyword, line, stack[-2][0] if len(stack) > 2 else None)
        (stack[-1][1] if stack else top).append(expr)
    if stack:
        if misplaced is not None and misplaced[2] is not None:
            raise ConfigError(
                f"{source}:{misplaced[2]}: '(' opened here is never closed (missing ')'): "
                f"{misplaced[0]} at line {misplaced[1]} sits inside it"
            )
        raise ConfigError(f"{source}:{stack[-1][0]}: '(' opened here is never closed (missing ')')")
    if len(top) != 1 or not isinstance(top[0], _List):
        raise ConfigError(
            f"{source}: expected exactly one (define ...) expression, found {len(top)} top-level elements"
        )
    return top[0]


def _keyword(expr: _Expr) -> str | None:
    return expr.text.lower() if isinstance(expr, _Symbol) else None


def _describe(expr: _Expr) -> str:
    if isinstance(expr, _Symbol):
        return f"'{expr.text}'"
    return "(" + " ".join(_describe(e).strip("'") for e in expr.items) + ")"


def _error(source: str, expr: _Expr, message: str) -> ConfigError:
    return ConfigError(f"{source}:{expr.line}: {message}")


def _symbol(expr: _Expr, source: str, what: str, pattern: re.Pattern[str] = _NAME) -> _Symbol:
    if not isinstance(expr, _Symbol) or not pattern.match(expr.text):
        form = "?name (a variable)" if pattern is _VARIABLE else "a name (letter, then letters, digits, '_' or '-')"
        raise _error(source, expr, f"{what} must be {form}, got {_describe(expr)}")
    return expr


def _name(expr: _Expr, source: str, what: str, pattern: re.Pattern[str] = _NAME) -> str:
    return _symbol(expr, source, what, pattern).text


def _define_header(root: _List, kind: str, source: str) -> tuple[str, tuple[_Expr, ...]]:
    """Checks `(define (<kind> NAME) ...)` and returns NAME and the sections after the header."""
    items = root.items
    if not items or _keyword(items[0]) != "define":
        raise _error(source, root, f"a PDDL {kind} starts with (define ({kind} NAME) ...), got {_describe(root)[:60]}")
    if (
        len(items) < 2
        or not isinstance(items[1], _List)
        or len(items[1].items) != 2
        or _keyword(items[1].items[0]) != kind
    ):
        raise _error(source, items[1] if len(items) > 1 else root, f"expected ({kind} NAME) after define")
    return _name(items[1].items[1], source, f"the {kind} name"), items[2:]


def _sections(
    exprs: Iterable[_Expr], source: str, valid: Sequence[str], repeatable: Sequence[str] = ()
) -> dict[str, list[_List]]:
    sections: dict[str, list[_List]] = {}
    for expr in exprs:
        keyword = _keyword(expr.items[0]) if isinstance(expr, _List) and expr.items else None
        if not isinstance(expr, _List) or keyword is None or keyword not in valid:
            raise _error(
                source,
                expr,
                f"unknown or unsupported section {_describe(expr)[:40]}; valid sections: {', '.join(valid)}",
            )
        if keyword in sections and keyword not in repeatable:
            raise _error(source, expr, f"section {keyword} appears twice")
        sections.setdefault(keyword, []).append(expr)
    return sections


def _typed_list(
    exprs: Sequence[_Expr], source: str, what: str, typing: bool, pattern: re.Pattern[str] = _NAME
) -> list[tuple[_Symbol, str]]:
    """Parses `a b - t1 c - t2 d` into (a, t1), (b, t1), (c, t2), (d, object)."""
    result: list[tuple[_Symbol, str]] = []
    pending: list[_Symbol] = []
    index = 0
    while index < len(exprs):
        expr = exprs[index]
        if isinstance(expr, _Symbol) and expr.text == "-":
            if not typing:
                raise _error(source, expr, f"'-' types the {what}, which needs the requirement :typing")
            if not pending or index + 1 == len(exprs):
                raise _error(source, expr, f"in the {what}, '-' must stand between names and a type name")
            type_name = _name(exprs[index + 1], source, f"the type of {pending[-1].text}")
            result += [(symbol, type_name) for symbol in pending]
            pending = []
            index += 2
            continue
        pending.append(_symbol(expr, source, f"each of the {what}", pattern))
        index += 1
    return result + [(symbol, ROOT_TYPE) for symbol in pending]


def _is_subtype(type_parents: Mapping[str, str], type_name: str, ancestor: str) -> bool:
    while True:
        if type_name == ancestor:
            return True
        if type_name == ROOT_TYPE:
            return False
        type_name = type_parents[type_name]


def _check_atom(
    type_parents: Mapping[str, str],
    predicates: Mapping[str, tuple[str, ...]],
    atom: Atom,
    term_types: Mapping[str, str],
    where: str,
    term_kind: str,
) -> Atom:
    """Checks that the atom uses a declared predicate with the right arity and terms of fitting types."""
    predicate, terms = atom[0], atom[1:]
    if predicate not in predicates:
        raise ConfigError(
            f"{where}: undefined predicate '{predicate}' in ({' '.join(atom)}); "
            f"declared predicates: {', '.join(sorted(predicates))}"
        )
    parameter_types = predicates[predicate]
    if len(terms) != len(parameter_types):
        signature = " ".join([predicate, *(f"?{t}" for t in parameter_types)])
        raise ConfigError(
            f"{where}: predicate '{predicate}' takes {len(parameter_types)} argument(s) ({signature}), "
            f"got {len(terms)} in ({' '.join(atom)})"
        )
    for position, (term, expected) in enumerate(zip(terms, parameter_types), start=1):
        if term not in term_types:
            raise ConfigError(
                f"{where}: unknown {term_kind} '{term}' in ({' '.join(atom)}); "
                f"valid {term_kind}s: {', '.join(term_types) or '(none)'}"
            )
        if not _is_subtype(type_parents, term_types[term], expected):
            raise ConfigError(
                f"{where}: {term_kind} '{term}' is a {term_types[term]}, but argument {position} of "
                f"'{predicate}' must be a {expected}, in ({' '.join(atom)})"
            )
    return atom


def _atom_expr(expr: _Expr, source: str, what: str, pattern: re.Pattern[str]) -> Atom:
    if not isinstance(expr, _List) or not expr.items:
        raise _error(source, expr, f"{what}: expected an atom (predicate term ...), got {_describe(expr)}")
    predicate = _name(expr.items[0], source, f"{what}: the predicate")
    return (
        predicate,
        *(_name(term, source, f"{what}: each argument of '{predicate}'", pattern) for term in expr.items[1:]),
    )


def _literals(
    expr: _Expr, source: str, what: str, allow_negative: bool, negative_hint: str, pattern: re.Pattern[str]
) -> list[tuple[bool, Atom, _Expr]]:
    """Flattens a conjunction of literals into (positive, atom, expression) triples."""
    if isinstance(expr, _Symbol):
        raise _error(source, expr, f"{what}: expected an atom, (not atom) or (and ...), got {_describe(expr)}")
    if not expr.items:
        return []
    keyword = _keyword(expr.items[0])
    if keyword == "and":
        return [
            lit
            for part in expr.items[1:]
            for lit in _literals(part, source, what, allow_negative, negative_hint, pattern)
        ]
    if keyword == "not":
        if not allow_negative:
            raise _error(source, expr, f"{what}: a negated atom {_describe(expr)} {negative_hint}")
        if len(expr.items) != 2:
            raise _error(source, expr, f"{what}: (not ...) takes exactly one atom, got {_describe(expr)}")
        return [(False, _atom_expr(expr.items[1], source, what, pattern), expr)]
    if keyword in ("or", "imply", "exists", "forall", "when", "increase"):
        raise _error(source, expr, f"{what}: '{keyword}' is not supported; only (and ...), atoms and (not atom)")
    return [(True, _atom_expr(expr, source, what, pattern), expr)]


# ---------------------------------------------------------------------------------------------------- domain


@dataclass(frozen=True)
class ActionSchema:
    """A lifted action; atoms hold variables such as '?o'."""

    name: str
    parameters: tuple[tuple[str, str], ...]
    pre_pos: tuple[Atom, ...]
    pre_neg: tuple[Atom, ...]
    add: tuple[Atom, ...]
    delete: tuple[Atom, ...]
    line: int


@dataclass(frozen=True)
class Domain:
    name: str
    requirements: frozenset[str]
    type_parents: Mapping[str, str]
    predicates: Mapping[str, tuple[str, ...]]
    actions: tuple[ActionSchema, ...]
    source: str

    def is_subtype(self, type_name: str, ancestor: str) -> bool:
        for name in (type_name, ancestor):
            if name != ROOT_TYPE and name not in self.type_parents:
                raise QueryError(
                    f"domain '{self.name}' has no type '{name}'; "
                    f"its types: {', '.join([ROOT_TYPE, *self.type_parents])}"
                )
        return _is_subtype(self.type_parents, type_name, ancestor)

    def check_atom(self, atom: Atom, object_types: Mapping[str, str], where: str) -> Atom:
        """Raises ConfigError (prefixed by `where`) unless the ground atom fits the predicate declarations."""
        return _check_atom(self.type_parents, self.predicates, atom, object_types, where, "object")


def parse_domain(text: str, source: str = "<domain>") -> Domain:
    root = _read_sexpr(text, source)
    name, rest = _define_header(root, "domain", source)
    sections = _sections(rest, source, (":requirements", ":types", ":predicates", ":action"), repeatable=(":action",))

    requirements: set[str] = set()
    for section in sections.get(":requirements", []):
        for expr in section.items[1:]:
            keyword = _keyword(expr)
            if keyword not in SUPPORTED_REQUIREMENTS:
                raise _error(
                    source,
                    expr,
                    f"unsupported requirement {_describe(expr)}; supported: {', '.join(SUPPORTED_REQUIREMENTS)}",
                )
            requirements.add(keyword)
    typing = ":typing" in requirements

    type_parents = _parse_types(sections.get(":types", []), source, typing)
    predicates = _parse_predicates(sections.get(":predicates", []), source, typing, type_parents)
    actions: list[ActionSchema] = []
    for section in sections.get(":action", []):
        action = _parse_action(section, source, requirements, type_parents, predicates)
        if any(a.name == action.name for a in actions):
            raise _error(source, section, f"action '{action.name}' is defined twice")
        actions.append(action)
    return Domain(name, frozenset(requirements), type_parents, predicates, tuple(actions), source)


def _parse_types(sections: list[_List], source: str, typing: bool) -> dict[str, str]:
    type_parents: dict[str, str] = {}
    declared: list[tuple[_Symbol, str]] = []
    for section in sections:
        if not typing:
            raise _error(source, section, "a :types section needs the requirement :typing")
        declared += _typed_list(section.items[1:], source, "types", typing)
    for symbol, parent in declared:
        if symbol.text == ROOT_TYPE:
            raise _error(source, symbol, f"'{ROOT_TYPE}' is the root type and has no parent")
        if symbol.text in type_parents:
            raise _error(source, symbol, f"type '{symbol.text}' is declared twice")
        type_parents[symbol.text] = parent
    # A parent named only after '-' is a type too, directly below the root (as common planners accept).
    for parent in list(type_parents.values()):
        if parent != ROOT_TYPE:
            type_parents.setdefault(parent, ROOT_TYPE)
    for symbol, _ in declared:
        seen = {symbol.text}
        current = type_parents[symbol.text]
        while current != ROOT_TYPE:
            if current in seen:
                raise _error(source, symbol, f"type '{symbol.text}' is its own ancestor (cycle through '{current}')")
            seen.add(current)
            current = type_parents[current]
    return type_parents


def _known_type(type_name: str, where: _Symbol, source: str, type_parents: Mapping[str, str]) -> str:
    if type_name != ROOT_TYPE and type_name not in type_parents:
        raise _error(
            source,
            where,
            f"unknown type '{type_name}' for {where.text}; declared types: {', '.join([ROOT_TYPE, *type_parents])}",
        )
    return type_name


def _parse_predicates(
    sections: list[_List], source: str, typing: bool, type_parents: Mapping[str, str]
) -> dict[str, tuple[str, ...]]:
    predicates: dict[str, tuple[str, ...]] = {}
    for section in sections:
        for expr in section.items[1:]:
            if not isinstance(expr, _List) or not expr.items:
                raise _error(
                    source, expr, f"a predicate declaration looks like (name ?x - type ...), got {_describe(expr)}"
                )
            name = _name(expr.items[0], source, "a predicate name")
            if name in predicates:
                raise _error(source, expr, f"predicate '{name}' is declared twice")
            parameters = _typed_list(expr.items[1:], source, f"parameters of predicate '{name}'", typing, _VARIABLE)
            predicates[name] = tuple(_known_type(t, s, source, type_parents) for s, t in parameters)
    return predicates


def _parse_action(
    section: _List,
    source: str,
    requirements: set[str],
    type_parents: Mapping[str, str],
    predicates: Mapping[str, tuple[str, ...]],
) -> ActionSchema:
    items = section.items
    if len(items) < 2:
        raise _error(
            source, section, "an action looks like (:action NAME :parameters (...) :precondition ... :effect ...)"
        )
    name = _name(items[1], source, "an action name")
    parts: dict[str, _Expr] = {}
    valid_parts = (":parameters", ":precondition", ":effect")
    rest = items[2:]
    for index in range(0, len(rest), 2):
        key = _keyword(rest[index])
        if key not in valid_parts:
            raise _error(
                source,
                rest[index],
                f"action '{name}': unknown part {_describe(rest[index])}; valid parts: {', '.join(valid_parts)}",
            )
        if index + 1 == len(rest):
            raise _error(source, rest[index], f"action '{name}': {key} has no value")
        if key in parts:
            raise _error(source, rest[index], f"action '{name}': {key} appears twice")
        parts[key] = rest[index + 1]
    if ":effect" not in parts:
        raise _error(source, section, f"action '{name}' has no :effect")

    parameter_expr = parts.get(":parameters", _List((), section.line))
    if not isinstance(parameter_expr, _List):
        raise _error(source, parameter_expr, f"action '{name}': :parameters must be a list (?x - type ...)")
    parameters: dict[str, str] = {}
    for symbol, type_name in _typed_list(
        parameter_expr.items, source, f"parameters of action '{name}'", ":typing" in requirements, _VARIABLE
    ):
        if symbol.text in parameters:
            raise _error(source, symbol, f"action '{name}': parameter {symbol.text} appears twice")
        parameters[symbol.text] = _known_type(type_name, symbol, source, type_parents)

    def checked(literals: list[tuple[bool, Atom, _Expr]], positive: bool) -> tuple[Atom, ...]:
        return tuple(
            _check_atom(
                type_parents, predicates, atom, parameters, f"{source}:{expr.line}: action '{name}'", "parameter"
            )
            for is_positive, atom, expr in literals
            if is_positive == positive
        )

    precondition = _literals(
        parts.get(":precondition", _List((), section.line)),
        source,
        f"precondition of '{name}'",
        ":negative-preconditions" in requirements,
        "needs the requirement :negative-preconditions",
        _VARIABLE,
    )
    effect = _literals(parts[":effect"], source, f"effect of '{name}'", True, "", _VARIABLE)
    return ActionSchema(
        name,
        tuple(parameters.items()),
        checked(precondition, True),
        checked(precondition, False),
        checked(effect, True),
        checked(effect, False),
        section.line,
    )


def load_domain(path: str | Path) -> Domain:
    return parse_domain(read_text(path, "PDDL domain file"), str(path))


# --------------------------------------------------------------------------------------------------- problem


@dataclass(frozen=True)
class Problem:
    name: str
    domain: Domain = field(repr=False)
    objects: Mapping[str, str]
    init: State
    goal_pos: frozenset[Atom]
    goal_neg: frozenset[Atom]
    source: str
    # container -> the most objects on or in it at once: a resource limit outside STRIPS, kept by the grounding
    capacities: Mapping[str, int] = field(default_factory=dict)

    def is_goal(self, state: State) -> bool:
        return self.goal_pos <= state and self.goal_neg.isdisjoint(state)

    def unsatisfied_goals(self, state: State) -> int:
        return len(self.goal_pos - state) + len(self.goal_neg & state)


def parse_problem(text: str, domain: Domain, source: str = "<problem>") -> Problem:
    root = _read_sexpr(text, source)
    name, rest = _define_header(root, "problem", source)
    sections = _sections(rest, source, (":domain", ":objects", ":init", ":goal"))
    for required in (":domain", ":goal"):
        if required not in sections:
            raise _error(source, root, f"problem '{name}' has no {required} section")
    domain_expr = sections[":domain"][0]
    if len(domain_expr.items) != 2:
        raise _error(source, domain_expr, "expected (:domain NAME)")
    domain_name = _name(domain_expr.items[1], source, "the domain name")
    if domain_name != domain.name:
        raise _error(
            source,
            domain_expr,
            f"problem '{name}' is for domain '{domain_name}', "
            f"but the loaded domain is '{domain.name}' ({domain.source})",
        )

    objects: dict[str, str] = {}
    for section in sections.get(":objects", []):
        for symbol, type_name in _typed_list(section.items[1:], source, "objects", ":typing" in domain.requirements):
            if symbol.text in objects:
                raise _error(source, symbol, f"object '{symbol.text}' is declared twice")
            objects[symbol.text] = _known_type(type_name, symbol, source, domain.type_parents)

    init: set[Atom] = set()
    for section in sections.get(":init", []):
        for expr in section.items[1:]:
            atom = _atom_expr(expr, source, "init", _NAME)
            init.add(domain.check_atom(atom, objects, f"{source}:{expr.line}: init"))

    goal = sections[":goal"][0]
    if len(goal.items) != 2:
        raise _error(source, goal, "(:goal ...) takes exactly one formula, e.g. (and (on box1 tray) ...)")
    literals = _literals(
        goal.items[1],
        source,
        "goal",
        ":negative-preconditions" in domain.requirements,
        "needs the requirement :negative-preconditions in the domain",
        _NAME,
    )
    checked = [
        (positive, domain.check_atom(atom, objects, f"{source}:{expr.line}: goal")) for positive, atom, expr in literals
    ]
    return Problem(
        name,
        domain,
        objects,
        frozenset(init),
        frozenset(a for positive, a in checked if positive),
        frozenset(a for positive, a in checked if not positive),
        source,
    )


def load_problem(path: str | Path, domain: Domain) -> Problem:
    return parse_problem(read_text(path, "PDDL problem file"), domain, str(path))


def with_capacities(problem: Problem, capacities: Mapping[str, int]) -> Problem:
    """The problem with container capacities (e.g. World.capacity of its trays and drawers)."""
    for name, capacity in capacities.items():
        if name not in problem.objects:
            raise ConfigError(
                f"problem '{problem.name}' ({problem.source}): capacity given for {name!r}, which is "
                f"not one of its objects"
            )
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ConfigError(
                f"problem '{problem.name}': capacity of {name!r} must be an integer >= 1, got {capacity!r}"
            )
    for name, count in Counter(atom[2] for atom in problem.goal_pos if atom[0] in CONTAINMENT).items():
        if count > capacities.get(name, count):
            raise ConfigError(
                f"problem '{problem.name}' ({problem.source}): the goal puts {count} objects into "
                f"{name!r}, whose capacity is {capacities[name]}"
            )
    return dataclasses.replace(problem, capacities=dict(capacities))


def contents(state: State, container: str) -> int:
    """How many objects are on or in `container` in `state`."""
    return sum(1 for atom in state if atom[0] in CONTAINMENT and len(atom) == 3 and atom[2] == container)


# ----------------------------------------------------------------------------------------------- world input

_MISSING = object()
# World body categories and the domain type each becomes.
_WORLD_TYPES = {"objects": "movable", "tables": "table", "trays": "tray", "cabinets": "cabinet", "drawers": "drawer"}
_SUPPORT_TYPES = ("table", "tray", "cabinet", "drawer")


def _field(container: Any, name: str, where: str, default: Any = _MISSING) -> Any:
    value = container.get(name, default) if isinstance(container, Mapping) else getattr(container, name, default)
    if value is _MISSING:
        raise ConfigError(f"{where}: missing field '{name}'")
    return value


def _world_entries(world_like: Any, category: str) -> list[tuple[str, Any]]:
    """(name, entry) pairs of one category: a mapping name -> entry, or a sequence of names or of entries with
    'name'."""
    collection = _field(world_like, category, "world", [] if category != "objects" else _MISSING)
    if isinstance(collection, Mapping):
        pairs = list(collection.items())
    elif isinstance(collection, str) or not isinstance(collection, Sequence):
        raise ConfigError(
            f"world {category}: expected a list of names or entries, or a mapping name -> entry, "
            f"got {type(collection).__name__}"
        )
    else:
        pairs = [
            (entry, entry) if isinstance(entry, str) else (_field(entry, "name", f"world {category}[{i}]"), entry)
            for i, entry in enumerate(collection)
        ]
    for name, _ in pairs:
        if not isinstance(name, str) or not _NAME.match(name):
            raise ConfigError(
                f"world {category}: body name {name!r} is not a valid PDDL name "
                f"(a letter, then letters, digits, '_' or '-')"
            )
    return pairs


def problem_from_world(world_like: Any, domain: Domain) -> str:
    """PDDL problem text from a world description (a mapping or an object with attributes).

    Fields: `objects` (entries with `name` and `support`: the table, tray or cabinet it stands on, or the drawer it
    lies in), `tables`, `trays`, `cabinets`, `drawers` (each optional: names, or entries with `name`; a drawer entry
    may have `open: bool`, default closed),
    `goal` (a list such as [["on", "box1", "tray_red"], ["in", "can1", "drawer"], ["closed", "drawer"]]) and an
    optional `name`. The goal is checked against the domain's predicates here, so errors name the world field.
    """
    body_types: dict[str, str] = {}
    entries: dict[str, list[tuple[str, Any]]] = {}
    for category, type_name in _WORLD_TYPES.items():
        if type_name not in domain.type_parents:
            raise ConfigError(
                f"domain '{domain.name}' ({domain.source}) has no type '{type_name}' for world {category}"
            )
        entries[category] = _world_entries(world_like, category)
        for name, _ in entries[category]:
            if name in body_types:
                raise ConfigError(f"world {category}: body name '{name}' is used twice")
            body_types[name] = type_name

    init: list[Atom] = [("handempty",)]
    for name, entry in entries["objects"]:
        if isinstance(entry, str):
            raise ConfigError(
                f"world objects '{name}': an object needs an entry with a 'support' field, got a bare name"
            )
        support = _field(entry, "support", f"world objects '{name}'")
        if not isinstance(support, str) or body_types.get(support) not in _SUPPORT_TYPES:
            supports = [n for n, t in body_types.items() if t in _SUPPORT_TYPES]
            raise ConfigError(
                f"world objects '{name}': support {support!r} is not a table, tray, cabinet or drawer "
                f"of the world; valid supports: {', '.join(supports) or '(none)'}"
            )
        init.append(("in" if body_types[support] == "drawer" else "on", name, support))
    for name, entry in entries["drawers"]:
        is_open = not isinstance(entry, str) and _field(entry, "open", f"world drawers '{name}'", False)
        if not isinstance(is_open, bool):
            raise ConfigError(f"world drawers '{name}': field 'open' must be true or false, got {is_open!r}")
        init.append(("open" if is_open else "closed", name))

    goal_entries = _field(world_like, "goal", "world")
    if isinstance(goal_entries, (str, Mapping)) or not isinstance(goal_entries, Sequence) or not goal_entries:
        raise ConfigError(
            f"world goal: expected a non-empty list of facts like ['on', 'box1', 'tray'], got {goal_entries!r}"
        )
    goal: list[Atom] = []
    for index, fact in enumerate(goal_entries):
        if (
            isinstance(fact, str)
            or not isinstance(fact, Sequence)
            or not fact
            or not all(isinstance(t, str) for t in fact)
        ):
            raise ConfigError(
                f"world goal[{index}]: expected a list of names like ['on', 'box1', 'tray'], got {fact!r}"
            )
        goal.append(domain.check_atom(tuple(fact), body_types, f"world goal[{index}]"))

    problem_name = _field(world_like, "name", "world", "world")
    if not isinstance(problem_name, str) or not _NAME.match(problem_name):
        raise ConfigError(
            f"world name {problem_name!r} is not a valid PDDL name (a letter, then letters, digits, '_' or '-')"
        )
    objects = "\n    ".join(
        f"{' '.join(n for n, _ in entries[c])} - {t}" for c, t in _WORLD_TYPES.items() if entries[c]
    )
    return (
        f"(define (problem {problem_name})\n  (:domain {domain.name})\n  (:objects\n    {objects})\n"
        f"  (:init\n    {' '.join(_atom_text(a) for a in init)})\n"
        f"  (:goal (and {' '.join(_atom_text(a) for a in goal)})))\n"
    )


def _atom_text(atom: Atom) -> str:
    return "(" + " ".join(atom) + ")"


# -------------------------------------------------------------------------------------------------- grounding


@dataclass(frozen=True)
class GroundAction:
    name: str
    args: tuple[str, ...]
    pre_pos: frozenset[Atom]
    pre_neg: frozenset[Atom]
    add: frozenset[Atom]
    delete: frozenset[Atom]
    switch: Switch
    capacity: int | None = None  # of the container this action puts an object into, if it has one

    def applicable(self, state: State) -> bool:
        return self.pre_pos <= state and self.pre_neg.isdisjoint(state) and not self._container_full(state)

    def _container_full(self, state: State) -> bool:
        # a capacity comes with a target (ground_actions sets it for actions that fill one)
        return (
            self.capacity is not None
            and self.switch.target is not None
            and contents(state, self.switch.target) >= self.capacity
        )

    def apply(self, state: State) -> State:
        if not self.applicable(state):
            missing = sorted(self.pre_pos - state)
            forbidden = sorted(self.pre_neg & state)
            full = (
                f", and {self.switch.target} is full ({self.capacity} objects)" if self._container_full(state) else ""
            )
            raise QueryError(
                f"action {self} is not applicable: missing {missing}, forbidden but true {forbidden}{full}"
            )
        # STRIPS: deletes first, so an atom both deleted and added stays true.
        return (state - self.delete) | self.add

    def __str__(self) -> str:
        return f"{self.name}({', '.join(self.args)})"


def ground_actions(problem: Problem) -> tuple[GroundAction, ...]:
    """All type-consistent groundings, in declaration order of actions and objects (so searches are deterministic)."""
    domain = problem.domain
    grounded: list[GroundAction] = []
    for schema in domain.actions:
        rule = SWITCH_OF_ACTION.get(schema.name)
        if rule is None:
            raise ConfigError(
                f"{domain.source}:{schema.line}: action '{schema.name}' has no kinematic switch; "
                f"actions the planner can turn into geometry: {', '.join(SWITCH_OF_ACTION)}"
            )
        needed = max(rule.object_parameter, rule.target_parameter or 0) + 1
        if len(schema.parameters) < needed:
            raise ConfigError(
                f"{domain.source}:{schema.line}: action '{schema.name}' needs at least {needed} parameter(s) "
                f"for its '{rule.kind}' switch, has {len(schema.parameters)}"
            )
        candidates = [
            [o for o, t in problem.objects.items() if domain.is_subtype(t, type_name)]
            for _, type_name in schema.parameters
        ]
        variables = [v for v, _ in schema.parameters]
        for args in itertools.product(*candidates):
            binding = dict(zip(variables, args))

            def bind(atoms: tuple[Atom, ...]) -> frozenset[Atom]:
                return frozenset((a[0], *(binding[t] for t in a[1:])) for a in atoms)

            switch = Switch(
                rule.kind,
                args[rule.object_parameter],
                None if rule.target_parameter is None else args[rule.target_parameter],
            )
            add = bind(schema.add)
            fills = any(atom[0] in CONTAINMENT and atom[2] == switch.target for atom in add if len(atom) == 3)
            grounded.append(
                GroundAction(
                    schema.name,
                    tuple(args),
                    bind(schema.pre_pos),
                    bind(schema.pre_neg),
                    add,
                    bind(schema.delete),
                    switch,
                    # fills: an atom names the target, so it is not None
                    problem.capacities.get(switch.target) if fills and switch.target is not None else None,
                )
            )
    return tuple(grounded)
