"""The YAML files that users write (scenarios, robots), parsed strictly.

Refused, each with the file and line: a document over MAX_BYTES, anchors and aliases (a scenario or a
robot file needs none, and nested aliases expand exponentially: a 9⁹ "billion laughs" grew past 6.7 GB),
tags other than YAML's own (SafeLoader's), and a key given twice in one mapping (the last one would
silently win).
"""

from __future__ import annotations

import yaml

from .errors import InputError

MAX_BYTES = 1 << 20


def parse_yaml(text: str, where: str):
    """(data, node): the document's Python value and its composed node tree (for key lines); (None,
    None) for an empty document."""
    if len(text.encode()) > MAX_BYTES:
        raise InputError(where, f"{len(text.encode())} bytes; a YAML file of at most {MAX_BYTES} was expected")
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            anchored = isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None
            if anchored:
                raise InputError(f"{where}:{event.start_mark.line + 1}", "YAML anchors and aliases (&, *) are not "
                                 "accepted: write each value out")
        loader = yaml.SafeLoader(text)
        try:
            node = loader.get_single_node()
            if node is None:   # (an empty document)
                return None, None
            _refuse_duplicates(node, where)
            data = loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f":{mark.line + 1}" if mark else ""
        raise InputError(f"{where}{line}", f"not valid YAML: {getattr(e, 'problem', None) or e}") from None
    return data, node


def _refuse_duplicates(node, where: str) -> None:
    if isinstance(node, yaml.MappingNode):
        seen: dict[str, int] = {}
        for key, value in node.value:
            line = key.start_mark.line + 1
            if key.value in seen:
                raise InputError(f"{where}:{line}: {key.value}", f"given twice (first at line {seen[key.value]}); "
                                 "each key once expected")
            seen[key.value] = line
            _refuse_duplicates(value, where)
    elif isinstance(node, yaml.SequenceNode):
        for item in node.value:
            _refuse_duplicates(item, where)


def key_lines(node, loc=()) -> dict[tuple, int]:
    """The 1-based line of every key and list item in the composed YAML tree."""
    out = {loc: node.start_mark.line + 1}
    if isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            out[loc + (key.value,)] = key.start_mark.line + 1
            out.update({k: v for k, v in key_lines(value, loc + (key.value,)).items() if k != loc + (key.value,)})
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            out.update(key_lines(item, loc + (i,)))
    return out


def line_of(lines: dict[tuple, int], loc: tuple) -> int:
    """The line of the deepest part of `loc` present in the file (a missing key: its parent's line)."""
    for n in range(len(loc), -1, -1):
        if loc[:n] in lines:
            return lines[loc[:n]]
    return 1


def dotted(loc: tuple) -> str:
    """A key path as the errors name it: edits[2].priority."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out
