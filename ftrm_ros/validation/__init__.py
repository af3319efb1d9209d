"""Independent finite-element oracles that the test suite uses to check the modal model."""
