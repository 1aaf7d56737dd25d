"""The studies' pinning of missed targets: what a study test lets through and refuses."""

from rollcan.studies.accuracy_checks import Target, regressions


def test_a_pinned_miss_may_not_get_worse_and_an_unpinned_one_is_refused():
    met = Target(1, "met", 0.04, 0.05, "0.04")
    missed = Target(1, "rate", 0.33, 0.3, "0.33")
    lead = Target(2, "lead", 0.27, 0.3, "0.27 s", at_least=True)
    pins = {(1, "rate"): 0.32, (2, "lead"): 0.28}
    assert regressions([met, missed, lead], pins) == []
    worse = Target(1, "rate", 0.36, 0.3, "0.36")  # more than 10 % over its pin
    later = Target(2, "lead", 0.24, 0.3, "0.24 s", at_least=True)
    new = Target(3, "roll", 0.2, 0.1, "0.2")
    problems = regressions([worse, later, new], pins)
    assert len(problems) == 3 and "missed" in problems[2]
