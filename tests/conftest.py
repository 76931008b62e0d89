import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
KTH = ROOT / "design" / "robots" / "kth_freeflyer.yaml"
ASTROBEE = ROOT / "design" / "robots" / "astrobee_planar.yaml"
APPENDIX_B = ROOT / "design" / "cases" / "appendix_b.yaml"


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, str(ROOT / "pipeline.py"), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


@pytest.fixture
def write_case(tmp_path):
    """Write a case file (dict, YAML-dumped) next to a copy-free robot reference."""
    import yaml

    def _write(data, name="case.yaml"):
        path = tmp_path / name
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        return path
    return _write


@pytest.fixture
def appendix_b_dict():
    import yaml
    data = yaml.safe_load(APPENDIX_B.read_text())
    data["robot"] = str(KTH)
    return data


@pytest.fixture(scope="session")
def appendix_b_orbit():
    """virtual_fault.json of Appendix B as the orbit stage writes it now (not the committed file)."""
    import json
    from design.artifacts import dumps
    from design.case import load_case
    from design.orbit.stage import orbit_stage
    return json.loads(dumps(orbit_stage(load_case(APPENDIX_B))))
