"""es_impedance.exceptions.command_line_warnings: what a command-line run shows of warnings."""

from __future__ import annotations

import io
import warnings

import pytest

from es_impedance.exceptions import SampledDataWarning, command_line_warnings


def _warn_twice_from_two_places():
    warnings.warn("arm: joint 'j6' is light", SampledDataWarning)


def test_each_message_once_as_one_line():
    out = io.StringIO()
    with command_line_warnings(out):
        _warn_twice_from_two_places()
        warnings.warn("arm: joint 'j6' is light", SampledDataWarning)  # same text, another place
        warnings.warn("another thing", RuntimeWarning)
        _warn_twice_from_two_places()
    assert out.getvalue().splitlines() == ["warning: arm: joint 'j6' is light", "warning: another thing"]


def test_errors_stay_errors_and_filters_are_restored():
    before = list(warnings.filters)
    show = warnings.showwarning
    with warnings.catch_warnings():
        warnings.simplefilter("error", SampledDataWarning)
        with pytest.raises(SampledDataWarning):
            with command_line_warnings(io.StringIO()):
                _warn_twice_from_two_places()
    assert warnings.filters == before and warnings.showwarning is show
