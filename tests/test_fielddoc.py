"""``critique.fielddoc``: the settings classes list their fields in ``help()``."""

import dataclasses

import pytest

from critique.conjectures import ConjectureSettings
from critique.experiments import ExperimentSettings
from critique.fielddoc import documented
from critique.robustness import RobustnessSettings
from critique.teach import TeachSettings


@pytest.mark.parametrize("cls", [TeachSettings, ExperimentSettings, ConjectureSettings,
                                 RobustnessSettings])
def test_every_settings_field_is_in_the_docstring(cls):
    head, attributes = cls.__doc__.split("\nAttributes:\n")
    assert head.strip()
    listed = [line.split()[0].rstrip(":") for line in attributes.splitlines()
              if line.startswith("    ") and not line.startswith("        ")]
    assert listed == [f.name for f in dataclasses.fields(cls)]


def test_a_field_with_its_string_is_listed_with_its_default():
    @documented
    @dataclasses.dataclass
    class Settings:
        """Some settings."""

        size: int = 3
        """How many.

        Two lines."""
        name: str = "x"
        """Its name."""

    assert Settings.__doc__ == ("Some settings.\n\nAttributes:\n    size = 3:\n        How many."
                                "\n\n        Two lines.\n    name = 'x':\n        Its name.")


def test_an_undocumented_field_or_a_plain_class_is_an_error():
    with pytest.raises(TypeError, match=r"field Bare\.count has no docstring"):
        @documented
        @dataclasses.dataclass
        class Bare:
            count: int = 0

    with pytest.raises(TypeError, match="Plain is not a dataclass"):
        @documented
        class Plain:
            pass
