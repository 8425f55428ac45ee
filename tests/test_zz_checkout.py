"""Runs last (collected in file-name order): the test suite leaves nothing in the checkout."""

from conftest import CHECKOUT_BEFORE, _checkout_files


def test_the_suite_left_nothing_in_the_checkout():
    left = sorted(_checkout_files() - CHECKOUT_BEFORE)
    assert not left, f"the test suite left files in the checkout: {', '.join(left)}"
