"""Model cards: both protocols and the near-field figures of every scored set."""

from __future__ import annotations

from pathlib import Path

from proxmap_ros.learning.cards import model_card

REPO = Path(__file__).resolve().parents[1]


def test_a_card_shows_both_protocols_and_the_near_field_of_its_model():
    scored = REPO / "models/eval/table1_living_depth/results.json"
    text = model_card(REPO / "models/proxmap.pt", [scored, REPO / "nowhere.json"], ["cmd"])
    assert "(a) The paper's protocol" in text and "(b) Evaluation cells" in text
    near = text[text.index("(c) The near field") :]
    assert "Within the stop distance (corridor 0-0.3 m)" in near
    assert "| ProxMaP |" in near and "[proxmap-4ep]" not in near  # only this card's model
    assert "Not scored on the set of" in text  # a missing evaluation is said, not skipped
