"""The maths tier: compiled kernels and the numbers behind the operators (see docs/architecture.md)."""
