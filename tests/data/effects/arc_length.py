"""A tube-property effect for the tests: the outer tube's curved section is longer than the design says."""

import dataclasses

from cannula_cli.api import effect, parameter
from cannula_cli.core.tubes import TubeSet


def longer_arc(tubes, values):
    outer = tubes.tubes[0]
    lengths = (outer.section_lengths[0] + values["tube1_arc_extra_mm"],) + tuple(outer.section_lengths[1:])
    return TubeSet((dataclasses.replace(outer, section_lengths=lengths),) + tubes.tubes[1:])


ARC_LENGTH = effect("outer_arc_length", "the outer tube's curved section is longer than designed", "tubes", longer_arc,
                    [parameter("tube1_arc_extra_mm", unit="mm", null=0.0, bounds=(-10.0, 10.0), scale=0.5)])
