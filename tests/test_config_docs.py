"""Every config field a flag sets is documented, and ``autoserl train --help`` says what it does."""

import subprocess
import sys
from dataclasses import dataclass, fields
from pathlib import Path

import pytest

from autoserl.config_docs import field_docs, first_sentence, flag_help
from autoserl.intervention import InterventionConfig
from autoserl.learner import SACConfig
from autoserl.trainer import TrainConfig

BIN = Path(sys.executable).parent


@pytest.mark.parametrize("cls", [TrainConfig, InterventionConfig, SACConfig])
def test_every_field_of_the_configs_is_documented(cls):
    docs = field_docs(cls)
    missing = [f.name for f in fields(cls) if not docs.get(f.name)]
    assert not missing, f"{cls.__name__} fields without documentation: {missing}"


@dataclass
class _ArgsStyle:
    """A config.

    Args:
        rate: how fast, in Hz. Raise it on a robot
            that can keep up.
        name: what to call it (e.g. ``"left"``).

    Measured on nothing.
    """

    rate: float = 10.0
    name: str = "x"
    undocumented: int = 0


@dataclass
class _AttributeStyle:
    width: int = 64
    """Features of the encoder :class:`Foo` feeds, 100% of them. More text."""

    depth: int = 2


def test_args_sections_and_attribute_docstrings_are_both_read():
    assert field_docs(_ArgsStyle) == {
        "rate": "how fast, in Hz. Raise it on a robot that can keep up.",
        "name": 'what to call it (e.g. ``"left"``).'}
    assert field_docs(_AttributeStyle) == {
        "width": "Features of the encoder :class:`Foo` feeds, 100% of them. More text."}


def test_first_sentence_stops_at_a_sentence_end_not_an_abbreviation():
    assert first_sentence("how fast, in Hz. Raise it.") == "how fast, in Hz."
    assert first_sentence('call it (e.g. ``"left"``); or not. Then.') == \
        'call it (e.g. ``"left"``); or not.'
    assert first_sentence("no full stop at all") == "no full stop at all"


def test_flag_help_is_plain_text_with_the_default_and_survives_argparse():
    assert flag_help(_AttributeStyle, "width", 64) == \
        "Features of the encoder Foo feeds, 100%% of them. (default 64)"
    assert flag_help(_AttributeStyle, "depth", 2) == "default 2"


def test_train_help_describes_each_flag():
    out = subprocess.run([BIN / "autoserl", "train", "--help"], capture_output=True, text=True,
                         check=True).stdout
    flat = " ".join(out.split())
    assert ("--iv-demo-buffer, --no-iv-demo-buffer store intervention steps in the demo buffer "
            "as well as the replay buffer") in flat
    assert "--sac-discount SAC_DISCOUNT Discount factor γ (paper Table A.1). (default 0.97)" in flat
    assert "--updates-per-step UPDATES_PER_STEP learner steps per env step" in flat
