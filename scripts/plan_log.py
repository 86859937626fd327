"""The scripted controller's pre-grasp plan at one pose, read from its debug log.

Shared by `plan-kinds.py` and `detour-branches.py`: `capture env rollout --policy scripted`
logs the plan (`pre-grasp path ...` at debug level) before its first step, so the rollout is
stopped as soon as that line appears.
"""
import os
import re
import subprocess

CAPTURE = os.environ.get("CAPTURE", "./target/release/capture")
LINE = re.compile(r"pre-grasp path\s+(.*)")
FIELD = re.compile(r'(\w+)=("[^"]*"|[\w.\-]+)')
COLOUR = re.compile(r"\x1b\[[0-9;]*m")


def plan_fields(scenario, seed, config):
    """The fields (name -> text) of the plan's debug line for the episode `seed` of
    `scenario` under the config file `config`; empty when no plan was logged."""
    env = dict(os.environ, RUST_LOG="capture_sim::task::scripted=debug", NO_COLOR="1")
    proc = subprocess.Popen(
        [CAPTURE, "env", "rollout", "--policy", "scripted", "--scenario", scenario,
         "--seed", str(seed), "--config", config, "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    fields = {}
    for line in proc.stderr:
        match = LINE.search(COLOUR.sub("", line))
        if match:
            fields = {k: v.strip('"') for k, v in FIELD.findall(match.group(1))}
            break
    proc.kill()
    proc.wait()
    return fields
