"""The validation layer is on for every test, and any error it reports
fails the test that was running (as in the Rust suite)."""

import os

os.environ["VKEM_VALIDATION"] = "1"

import pytest  # noqa: E402

import vkem  # noqa: E402


@pytest.fixture(autouse=True)
def no_validation_errors():
    before = len(vkem.validation_errors())
    yield
    errors = vkem.validation_errors()[before:]
    assert not errors, f"the validation layer reported: {errors[0]}"
