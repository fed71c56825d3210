"""A scenario carried out with every robot on its own host: network namespaces joined by veths.

    sudo .venv/bin/python bench/bench_separate_hosts.py --scenario fig5 \
        --plan tests/data/fig5_plan.json [--seed 0] [--json OUT] [--lock FILE]

The sim and the planner run on host 0 and agent i on host i + 1 (:class:`swarm_sim.netns.
HostNetwork`: one namespace each, a veth to a bridge, Fast DDS restricted to UDPv4), as in
``tests/integration/test_separate_hosts.py``, which does the same for the short scenario.
Reports whether the load reached the goal, the steps, the final load error, the wall time
and the turn latency, the packets and bytes every host's link carried, and the same run on
one host (``run_scenario``) beside it: the same seed and plan give the same run step for
step, whatever the transport (the lockstep of :mod:`swarm_agent.sync`). Needs root.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swarm_sim import scenarios
from swarm_sim.netns import HostNetwork, NetnsUnavailable
from swarm_sim.run_scenario import system_commands


def run_on_hosts(path: Path, n: int, seed: int, plan: Path, work: Path, domain: int) -> dict:
    """Run sim + planner on host 0 and agent i on host i + 1; return the sim's result."""
    result_path = work / 'sim_result.json'
    commands = system_commands(path, n, seed=seed, plan_file=plan, result_path=result_path)
    placement = {'sim': 0, 'planner': 0, **{f'agent_{i}': i + 1 for i in range(n)}}
    with HostNetwork(1 + n) as network:
        before = network.counters()
        tic = time.perf_counter()
        procs = {name: network.start(placement[name], argv, domain_id=domain, name=name,
                                     log_dir=work / 'logs')
                 for name, argv in commands.items()}
        sim = procs['sim']
        while sim.running():
            time.sleep(0.5)
        wall = time.perf_counter() - tic
        grown = [after - earlier for after, earlier in zip(network.counters(), before)]
    if sim.returncode != 0:
        raise SystemExit(f'sim exited with {sim.returncode}: see {work / "logs"}')
    result = json.loads(result_path.read_text())
    result['wall_s'] = wall
    result['links'] = [{'host': h, 'tx_packets': g.tx_packets, 'rx_packets': g.rx_packets,
                        'tx_bytes': g.tx_bytes, 'rx_bytes': g.rx_bytes}
                       for h, g in enumerate(grown)]
    return result


def main() -> None:
    """Run the benchmark and print (and optionally write) its figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--scenario', default='fig5')
    parser.add_argument('--plan', type=Path, required=True, help='a plan --json file')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json', type=Path, default=None)
    parser.add_argument('--lock', type=Path, default=None,
                        help='hold this lock file (flock) during each run')
    args = parser.parse_args()
    scenario = scenarios.load(args.scenario)
    path = scenarios.scenario_path(args.scenario).resolve()
    work = Path(tempfile.mkdtemp(prefix='bench_hosts-'))
    with contextlib.ExitStack() as stack:
        if args.lock is not None:
            fcntl.flock(stack.enter_context(open(args.lock, 'w')), fcntl.LOCK_EX)
        load_before = os.getloadavg()
        try:
            hosts = run_on_hosts(path, scenario.n_agents, args.seed, args.plan.resolve(),
                                 work / 'hosts', 200 + os.getpid() % 30)
        except NetnsUnavailable as err:
            raise SystemExit(f'separate hosts unavailable here: {err}') from None
        out = work / 'one_host'
        subprocess.run([sys.executable, '-c', 'from swarm_sim.run_scenario import main; main()',
                        '--scenario', str(path), '--seed', str(args.seed), '--plan',
                        str(args.plan.resolve()), '--out', str(out),
                        '--domain-id', str(170 + os.getpid() % 30)],
                       check=True, capture_output=True)
        one = json.loads((out / 'report.json').read_text())
    keys = ('reached', 'steps', 'final_load_error', 'turn_latency_ms', 'sim_wall_s')
    figures = {
        'scenario': args.scenario, 'seed': args.seed, 'plan': str(args.plan),
        'load_average_before': load_before, 'load_average_after': os.getloadavg(),
        'separate_hosts': {**{k: hosts[k] for k in keys}, 'wall_s': hosts['wall_s'],
                           'links': hosts['links']},
        'one_host': {**{k: one[k] for k in keys}, 'wall_s': one['wall_s']},
        'same_run': all(hosts[k] == one[k] for k in ('reached', 'steps', 'final_load_error')),
    }
    print(json.dumps(figures, indent=2))
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + '\n')


if __name__ == '__main__':
    main()
