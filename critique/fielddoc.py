"""``documented``: a settings dataclass whose ``help()`` lists its fields.

The settings classes (``TeachSettings``, ``ExperimentSettings``, ...) document each
field with a string literal under it, where a reader of the source looks. ``help()``
and ``__doc__`` do not see those strings; :func:`documented` appends them to the
class docstring as an ``Attributes:`` section, each field with its default, so the
text is written once, beside the field.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap
from typing import TypeVar

__all__ = ["documented"]

C = TypeVar("C", bound=type)


def _field_docs(cls: type) -> dict[str, str]:
    """The string literal under each annotated field of ``cls``'s body, by field name."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0]
    assert isinstance(body, ast.ClassDef)
    docs = {}
    for field, after in zip(body.body, body.body[1:], strict=False):
        if (isinstance(field, ast.AnnAssign) and isinstance(field.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            docs[field.target.id] = inspect.cleandoc(after.value.value)
    return docs


def documented(cls: C) -> C:
    """Append an ``Attributes:`` section to the docstring of the dataclass ``cls``: every
    field, its default and the string literal under it in the class body.

    Without the source (a frozen application), the docstring is left as it is.

    Raises:
        TypeError: if ``cls`` is not a dataclass, or a field has no string under it
            (so that a new field cannot go undocumented).
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"documented: {cls.__name__} is not a dataclass")
    try:
        docs = _field_docs(cls)
    except OSError:  # no source to read
        return cls
    lines = []
    for f in dataclasses.fields(cls):
        if f.name not in docs:
            raise TypeError(f"documented: field {cls.__name__}.{f.name} has no docstring")
        default = (f" = {f.default!r}" if f.default is not dataclasses.MISSING else
                   " = <factory>" if f.default_factory is not dataclasses.MISSING else "")
        lines.append(f"    {f.name}{default}:")
        lines.extend(textwrap.indent(docs[f.name], " " * 8).splitlines())
    cls.__doc__ = f"{inspect.cleandoc(cls.__doc__ or '')}\n\nAttributes:\n" + "\n".join(lines)
    return cls
