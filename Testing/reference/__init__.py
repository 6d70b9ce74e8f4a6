"""Plain implementations that exist only as the tests' references."""
