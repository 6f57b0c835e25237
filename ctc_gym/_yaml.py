"""Safe, bounded YAML: plain data only, with limits on size, nesting and alias expansion."""

from __future__ import annotations

from typing import Any

#: Largest document [bytes], deepest nesting and most values once aliases are expanded.
MAX_YAML_BYTES = 64 * 1024
MAX_YAML_DEPTH = 32
MAX_YAML_NODES = 10_000


def _clip(message: str, limit: int = 400) -> str:
    """One line of at most ``limit`` characters."""
    message = " ".join(str(message).split())
    return message if len(message) <= limit else message[: limit - 3] + "..."


def load_yaml_text(text: str, label: str) -> Any:
    """Parse one YAML document safely (plain data only, see the module docstring).

    Raises ``ValueError`` ("<label>: ...", one line) on malformed YAML, a tag that is not plain
    data (``!!python/object``, ...), nesting deeper than ``MAX_YAML_DEPTH``, aliases expanding to
    more than ``MAX_YAML_NODES`` nodes, or a document over ``MAX_YAML_BYTES``.
    """
    import yaml

    if len(text.encode("utf-8", "surrogatepass")) > MAX_YAML_BYTES:
        raise ValueError(f"{label}: the document is larger than {MAX_YAML_BYTES} bytes")

    class _LimitError(Exception):
        pass

    class Loader(yaml.SafeLoader):
        depth = 0

        def compose_node(self, parent, index):  # PyYAML's signature
            Loader.depth += 1
            try:
                if Loader.depth > MAX_YAML_DEPTH:
                    raise _LimitError(f"nesting deeper than {MAX_YAML_DEPTH} levels")
                return super().compose_node(parent, index)
            finally:
                Loader.depth -= 1

    def expanded(node: Any, seen: dict[int, int], stack: set[int]) -> int:
        key = id(node)
        if key in seen:
            return seen[key]
        if key in stack:
            raise _LimitError("a recursive alias")
        stack.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            total += sum(expanded(v, seen, stack) for v in node.value)
        elif isinstance(node, yaml.MappingNode):
            total += sum(expanded(k, seen, stack) + expanded(v, seen, stack) for k, v in node.value)
        stack.discard(key)
        if total > MAX_YAML_NODES:
            raise _LimitError(f"more than {MAX_YAML_NODES} values once aliases are expanded")
        seen[key] = total
        return total

    loader = None
    try:
        loader = Loader(text)  # the reader refuses non-printable characters here
        node = loader.get_single_node()
        if node is None:
            return None
        expanded(node, {}, set())
        return loader.construct_document(node)
    except _LimitError as exc:
        raise ValueError(f"{label}: refused YAML: {exc}") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        what = exc.problem or exc.context or "malformed document"
        raise ValueError(_clip(f"{label}: invalid YAML{where}: {what}")) from None
    except (yaml.YAMLError, RecursionError) as exc:
        raise ValueError(_clip(f"{label}: invalid YAML: {exc}")) from None
    finally:
        if loader is not None:
            loader.dispose()
