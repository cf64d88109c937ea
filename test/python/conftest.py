import os
import sys

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
# Behind the devel space's package (which also carries the generated messages), so that
# the tests still run from a plain checkout for the parts that need no messages.
sys.path.append(os.path.join(REPO, "src"))


def simulated_bag(folder, scenario_file, duration, name="run.bag"):
    """Simulates a scenario of cfg/scenarios for `duration` seconds into folder/name.
    Returns (bag path, scenario, epochs)."""
    from uwb_novelty_ekf import simulator

    s = simulator.load_scenario(os.path.join(REPO, "cfg", "scenarios", scenario_file))
    s["trajectory"]["duration"] = duration
    gt, epochs = simulator.simulate(s)
    bag = os.path.join(str(folder), name)
    simulator.write_bag(bag, gt, epochs)
    return bag, s, epochs
