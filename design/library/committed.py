"""The committed fault libraries (design/libraries.yaml, issue 13): which robots get a library in
``make artifacts`` and ``pipeline.py check``, with their K and tuning."""
from dataclasses import dataclass
from pathlib import Path

from design.validate import Reader, load_yaml

ROOT = Path(__file__).resolve().parents[2]
LIBRARIES = ROOT / "design" / "libraries.yaml"
ROBOTS = ROOT / "design" / "robots"


@dataclass(frozen=True)
class LibrarySpec:
    robot: str               # the robot file's stem (its artifact folder)
    robot_file: Path
    max_failures: int
    tuning_file: Path


def committed_libraries(path=LIBRARIES):
    """{robot name: LibrarySpec} of design/libraries.yaml (InputError naming the file and field)."""
    data, _ = load_yaml(path)
    r = Reader(path, data)
    r.check_keys(["libraries"])
    libs = r.sub("libraries")
    out = {}
    for name in sorted(libs.data):
        one = libs.sub(name)
        one.check_keys(["max_failures", "tuning"])
        robot_file = ROBOTS / f"{name}.yaml"
        if not robot_file.is_file():
            one.fail(None, f"no robot file design/robots/{name}.yaml")
        tuning = (Path(path).parent / one.string("tuning")).resolve()
        if not tuning.is_file():
            one.fail("tuning", f"no file {tuning}")
        out[str(name)] = LibrarySpec(str(name), robot_file, one.integer("max_failures", lo=0, hi=8), tuning)
    return out
