"""The house's layering holds (import-linter contracts in pyproject.toml)."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_import_contracts_hold():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).parent / "lint-imports")
    p = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    assert "0 broken" in p.stdout


def test_the_docs_name_every_built_in_model_and_study():
    # docs/extending.md's table listed the first release's models (pd, rsmc, power-law,
    # dryden, paper) after six more had shipped, and docs/sweeps.md three of four studies
    import re

    from quadwind.models import registry
    from quadwind.runs.sweep.study import builtin_study_names

    table = (ROOT / "docs" / "extending.md").read_text()
    for family in registry.FAMILIES:
        row = re.search(rf"^\| {family} \|.*\| ([^|]*) \|$", table, re.M)
        assert row, family
        listed = tuple(sorted(re.findall(r"`([^`]+)`", row.group(1))))
        builtin = tuple(
            n for n in registry.names(family) if registry.get(family, n).source.get("builtin")
        )
        assert listed == builtin, family
    sweeps = (ROOT / "docs" / "sweeps.md").read_text()
    line = sweeps[sweeps.index("Built-in studies live in") :].split("\n\n")[0]
    assert set(re.findall(r"`([a-z0-9-]+)`", line)) == set(builtin_study_names())
