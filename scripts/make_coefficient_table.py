"""Regenerate relight/data/coefficients.json: the studio config's working spaces, every CIE observer.

    python scripts/make_coefficient_table.py

tests/test_coefficients.py recomputes the table and fails if the checked-in one differs.
"""

from relight.colorimetry.coefficient_table import write_table

if __name__ == "__main__":
    write_table()
