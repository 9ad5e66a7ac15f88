"""The shared vocabulary: one definition, used by the stack, the prompts and the simulator."""

import re

from wmnav_plan import vocabulary as voc
from wmnav_plan.vlm import parsing, priors, prompt_reading
from wmnav_plan.vlm.prompts import render, template, template_fields, template_names
from wmnav_sim.house import model


def test_the_tables_agree():
    assert set(voc.GOAL_NAMES) == set(voc.GOAL_CATEGORIES)
    assert set(voc.ROOM_NAMES) == set(voc.ROOM_TYPES)
    assert voc.MOSAIC_SHAPE[0] * voc.MOSAIC_SHAPE[1] == len(voc.PANORAMA_HEADINGS_DEG)
    assert voc.PANORAMA_ANGLES == tuple(int(h) for h in voc.PANORAMA_HEADINGS_DEG)


def test_everyone_uses_the_one_definition():
    assert model.GOAL_CATEGORIES is voc.GOAL_CATEGORIES and model.ROOM_TYPES is voc.ROOM_TYPES
    assert priors.GOAL_CATEGORIES is voc.GOAL_CATEGORIES and priors.ROOM_TYPES is voc.ROOM_TYPES
    assert prompt_reading.ROOM_NAMES is voc.ROOM_NAMES
    assert parsing.ANGLES is voc.PANORAMA_ANGLES


def test_templates_take_the_panorama_angles_as_fields():
    for name in template_names():
        text = template(name)
        # no list of two or more panorama angles written out in a template's instructions
        # (the reply examples, inside {{ }}, name single angles)
        instructions = re.sub(r"\{\{.*?\}\}", "", text, flags=re.S)
        assert not re.search(r"\b30\b[ ,]+90\b", instructions), name
        assert "angles" not in template_fields(name)
    text = render("predict", goal="bed")
    assert "Layout: 2x3 mosaic, angles 30 90 150 210 270 330 (row-major)" in text
    assert "Top row: 30, 90, 150; bottom row: 210, 270, 330." in text
    assert "(the robot faces between 330 and 30)" in text
    assert prompt_reading.mosaic_layout(text) == (2, 3, list(voc.PANORAMA_ANGLES))
