"""Shared test setup: import jaxbed first, so float64 is on before any test builds an array."""

import jaxbed  # noqa: F401
