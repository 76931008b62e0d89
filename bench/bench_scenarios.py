"""Wall time of `pipeline.py scenarios` for the 12-thruster planar Astrobee layout
(issue 2: "well under a second"). Reports the in-process time of the table and the
whole command (interpreter start and imports included), best of 5."""
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from design.scenarios.robot import load_robot  # noqa: E402
from design.scenarios.table import scenario_table  # noqa: E402

robot = load_robot(ROOT / "design/robots/astrobee_planar.yaml")
table_times, cmd_times = [], []
for _ in range(5):
    t = time.perf_counter()
    scenario_table(robot)
    table_times.append(time.perf_counter() - t)
    t = time.perf_counter()
    subprocess.run([sys.executable, str(ROOT / "pipeline.py"), "scenarios", "--robot",
                    str(ROOT / "design/robots/astrobee_planar.yaml"), "--no-write"], check=True,
                   capture_output=True)
    cmd_times.append(time.perf_counter() - t)
print(f"scenario table, 12 thrusters (4096 subsets, {len(scenario_table(robot)['unique'])} classes): "
      f"best {min(table_times):.3f} s in process, {min(cmd_times):.3f} s for the whole command")
