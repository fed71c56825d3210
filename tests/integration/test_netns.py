"""Separate hosts (issue 7, item 6): DDS between network namespaces, and the harness's teardown.

Each test builds its own hosts with ``swarm_sim.netns`` (skipped, saying why, where network
namespaces cannot be created). The DDS tests show that our own tools talk across the links:
``replay`` on one host, ``record --all`` (or a node of the test) on another; the bag holds
every message, the recorder maps no Fast DDS shared-memory segment, and the hosts' ``eth0``
byte counters grew by more than the payload that travelled (had the data gone through
shared memory, only the discovery traffic, about 80 kB, would have crossed). Waits are on
discovery and on the processes' ends, each bounded; every process is ended by pid and every
namespace deleted, also when a test fails.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Dict, Iterator, List

import pytest
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader

from swarm_msgs_py.bag import message_class
from swarm_sim.netns import (NETNS_DIR, HostNetwork, NetnsError, NetnsUnavailable,
                             read_counters, remove_stale, run_on_hosts)

pytestmark = pytest.mark.integration

# What crosses in the DDS test: sample -> (replay arguments, {topic: type}).
TRAFFIC = {
    'talker': (['--rate', '5'], {'/topic': 'std_msgs/msg/String'}),
    # /amcl_pose is transient local, keep_last(1) (replayed so): at rate 50 (~70 messages/s)
    # a reader at load ~11 lost one; at 20 it keeps up.
    'nav2_turtlebot': (['--topics', '/odom', '/amcl_pose', '--rate', '20'],
                       {'/odom': 'nav_msgs/msg/Odometry',
                        '/amcl_pose': 'geometry_msgs/msg/PoseWithCovarianceStamped'}),
}


def _payloads(folder: Path) -> Dict[str, List[bytes]]:
    out: Dict[str, List[bytes]] = {}
    for path in sorted(folder.glob('*.mcap')):
        with open(path, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
                topic = channel.topic if channel.topic.startswith('/') else '/' + channel.topic
                out.setdefault(topic, []).append(message.data)
    return out


def _canonical(payloads: List[bytes], type_name: str) -> List[str]:
    """Deserialized field reprs (CDR padding bytes differ between serializers)."""
    cls = message_class(type_name)
    return [repr(deserialize_message(bytes(p), cls)) for p in payloads]


def _fastdds_shm_maps(pid: int) -> List[str]:
    """The Fast DDS shared-memory segments that process ``pid`` has mapped."""
    with open(f'/proc/{pid}/maps', encoding='utf-8') as maps:
        return [line.split()[-1] for line in maps
                if '/dev/shm/fastrtps' in line or '/dev/shm/fastdds' in line]


def _environ(pid: int) -> Dict[str, str]:
    with open(f'/proc/{pid}/environ', 'rb') as stream:
        items = [i.decode(errors='replace') for i in stream.read().split(b'\0') if b'=' in i]
    return dict(i.split('=', 1) for i in items)


def test_replay_on_one_host_record_on_another_crosses_the_link(
        host_network: Callable, samples_dir: Path, tmp_path: Path, domain_id: int,
        executable: Callable) -> None:
    network: HostNetwork = host_network(2)
    out = tmp_path / 'recorded'
    before = network.counters()
    record = network.start(1, [executable('record'), '-o', str(out), '--all'],
                           domain_id=domain_id, name='record', log_dir=tmp_path / 'logs')
    replays = [network.start(0, [executable('replay'), str(samples_dir / sample), *args,
                                 '--wait-for-subscribers', '30'],
                             domain_id=domain_id, name=f'replay_{sample}',
                             log_dir=tmp_path / 'logs')
               for sample, (args, _) in TRAFFIC.items()]
    for proc in [record, *replays]:
        assert proc.in_namespace() or not proc.running()
        assert _environ(proc.pid)['FASTDDS_BUILTIN_TRANSPORTS'] == 'UDPv4'
    # replay starts once record has subscribed to all its topics (discovery), then ends.
    for proc in replays:
        assert proc.wait(timeout=60) == 0, proc.stderr()[-3000:]
    assert record.running(), record.stderr()[-3000:]
    assert _fastdds_shm_maps(record.pid) == []
    assert record.stop(timeout=15.0, sig=signal.SIGINT) == 0, record.stderr()[-3000:]
    grown = [after - earlier for after, earlier in zip(network.counters(), before)]

    payload_bytes = 0
    with Reader(out) as reader:
        for sample, (_, topics) in TRAFFIC.items():
            sent = _payloads(samples_dir / sample)
            for topic, type_name in topics.items():
                conns = [c for c in reader.connections if c.topic == topic]
                assert [c.msgtype for c in conns] == [type_name]
                got = [bytes(raw) for _, _, raw in reader.messages(connections=conns)]
                assert _canonical(got, type_name) == _canonical(sent[topic], type_name), topic
                payload_bytes += sum(len(p) for p in sent[topic])
    assert payload_bytes > 1_900_000  # 10 strings, 2639 odometries, 135 poses
    # Everything the recorder received came in over host 1's eth0, sent by host 0's.
    assert grown[0].tx_bytes > payload_bytes and grown[1].rx_bytes > payload_bytes, grown
    assert grown[1].rx_packets > 2774
    print(f'\nlink counters grown: host0 {grown[0]}, host1 {grown[1]}; '
          f'payload {payload_bytes} bytes')


OBSERVER = """
import json, sys, time
from swarm_sim.netns import HostNetwork
HostNetwork.enter_by_name(sys.argv[1])          # before rclpy.init, as run_scenario does
import rclpy
from rclpy.qos import QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('observer')
got = []
node.create_subscription(String, '/topic', lambda m: got.append(m.data), QoSProfile(
    depth=100, history=QoSHistoryPolicy.KEEP_ALL, reliability=QoSReliabilityPolicy.RELIABLE))
deadline = time.monotonic() + float(sys.argv[2])
while len(got) < 10 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps(got))
"""


def test_a_process_that_enters_a_host_talks_on_it(
        host_network: Callable, samples_dir: Path, tmp_path: Path, domain_id: int,
        executable: Callable) -> None:
    """The pattern of ``run_scenario``: a process joins a host, then starts its own node.

    It must enter before its first ``rclpy.init``: Fast DDS enumerates the network
    interfaces once per process (a participant created later in another namespace still
    uses the first ones; measured: discovery then fails), so this runs in a fresh process.
    """
    network: HostNetwork = host_network(2)
    before = network.counters()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), FASTDDS_BUILTIN_TRANSPORTS='UDPv4')
    observer = subprocess.Popen([sys.executable, '-c', OBSERVER, network.names[1], '90'],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env, start_new_session=True)
    try:
        replay = network.start(0, [executable('replay'), str(samples_dir / 'talker'),
                                   '--rate', '5', '--topics', '/topic',
                                   '--wait-for-subscribers', '60'],
                               domain_id=domain_id, name='replay', log_dir=tmp_path / 'logs')
        out, err = observer.communicate(timeout=120)
        assert replay.wait(timeout=60) == 0, replay.stderr()[-3000:]
    finally:
        if observer.poll() is None:
            os.killpg(observer.pid, signal.SIGKILL)
            observer.wait(timeout=10)
    assert observer.returncode == 0, err[-3000:]
    texts = json.loads(out.strip().splitlines()[-1])
    assert texts == [f'Hello, world! {i}' for i in range(10)]
    grown = [after - earlier for after, earlier in zip(network.counters(), before)]
    assert grown[1].rx_bytes > sum(len(t) for t in texts) and grown[0].tx_bytes > 0


def test_entered_moves_the_thread_and_back(host_network: Callable) -> None:
    """``entered`` puts the calling thread on a host and always brings it back."""
    network: HostNetwork = host_network(2)
    own = os.stat(f'/proc/self/task/{threading.get_native_id()}/ns/net').st_ino
    host1 = os.stat(NETNS_DIR / network.names[1]).st_ino
    with network.entered(1):
        assert os.stat(f'/proc/self/task/{threading.get_native_id()}/ns/net').st_ino == host1
    assert os.stat(f'/proc/self/task/{threading.get_native_id()}/ns/net').st_ino == own


def _gone(pid: int) -> bool:
    """Tell whether ``pid`` has ended (absent, or a zombie that its new parent has to reap)."""
    try:
        with open(f'/proc/{pid}/stat', encoding='utf-8') as stat:
            return stat.read().rsplit(') ', 1)[-1][:1] in ('Z', 'X')
    except FileNotFoundError:
        return True


def test_processes_are_the_nodes_and_their_groups_end(
        host_network: Callable, tmp_path: Path, wait_until: Callable) -> None:
    network: HostNetwork = host_network(2)
    # The command starts a grandchild (same process group); both must end.
    child = ('import subprocess, sys, time\n'
             'g = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])\n'
             'print(g.pid, flush=True)\n'
             'time.sleep(120)\n')
    proc = network.start(1, [sys.executable, '-c', child], domain_id=7, name='parent',
                         log_dir=tmp_path)
    assert proc.in_namespace() and proc.exec_done()
    assert os.path.realpath(f'/proc/{proc.pid}/exe') == os.path.realpath(sys.executable)
    assert os.getpgid(proc.pid) == proc.pid
    pids = {n: subprocess.run(['ip', 'netns', 'pids', n], capture_output=True, text=True,
                              check=True).stdout.split() for n in network.names}
    assert str(proc.pid) in pids[network.names[1]]
    assert str(proc.pid) not in pids[network.names[0]]
    assert wait_until(lambda: proc.stdout().strip() != '', 10.0), proc.stderr()
    grandchild = int(proc.stdout())
    assert os.getpgid(grandchild) == proc.pid
    assert proc.stop(timeout=2.0) == -signal.SIGTERM
    assert wait_until(lambda: _gone(grandchild), 5.0)
    with pytest.raises(NetnsError, match='exec of "no-such-program-here" failed'):
        network.start(0, ['no-such-program-here'], domain_id=7, log_dir=tmp_path)


def test_topology_addresses_and_multicast_route(host_network: Callable) -> None:
    network: HostNetwork = host_network(3)
    assert network.addresses == ['10.77.0.1', '10.77.0.2', '10.77.0.3']
    for name, address in zip(network.names, network.addresses):
        addrs = json.loads(subprocess.run(['ip', '-n', name, '-j', 'addr', 'show', 'dev', 'eth0'],
                                          capture_output=True, text=True, check=True).stdout)
        assert [a['local'] for a in addrs[0]['addr_info']] == [address]
        routes = subprocess.run(['ip', '-n', name, 'route', 'show'], capture_output=True,
                                text=True, check=True).stdout
        assert '224.0.0.0/4 dev eth0' in routes
        links = json.loads(subprocess.run(['ip', '-n', name, '-j', 'link', 'show'],
                                          capture_output=True, text=True, check=True).stdout)
        up = {link['ifname']: 'UP' in link['flags'] for link in links}
        assert up == {'lo': True, 'eth0': True}
    # Nothing in the caller's namespace: no bridge, no veth of ours there.
    own = subprocess.run(['ip', '-j', 'link', 'show'], capture_output=True, text=True,
                         check=True).stdout
    assert network.run_id not in own and read_counters(network.switch, 'br0').rx_bytes >= 0
    other: HostNetwork = host_network(1)  # a concurrent run gets its own names
    assert set(other.names).isdisjoint(network.names)


def test_failure_in_the_block_deletes_everything(tmp_path: Path, no_netns: Callable) -> None:
    try:
        with HostNetwork(2) as network:
            names = network.exists()
            proc = network.start(0, [sys.executable, '-c', 'import time; time.sleep(120)'],
                                 domain_id=9, log_dir=tmp_path)
            raise KeyError('boom')
    except NetnsUnavailable as err:
        no_netns(err)
    except KeyError:
        pass
    assert len(names) == 3
    assert network.exists() == [] and not proc.running()
    assert not any((NETNS_DIR / n).exists() for n in names)


OWNER = '''
import json, sys
from swarm_sim.netns import HostNetwork
network = HostNetwork(2)
proc = network.start(1, [sys.executable, "-c", "import time; time.sleep(120)"], domain_id=11)
print(json.dumps({"names": network.exists(), "pid": proc.pid}), flush=True)
sys.stdin.read()  # until the test closes stdin (or a signal ends the owner)
network.close()
'''


@contextlib.contextmanager
def _owner(tmp_path: Path, no_netns: Callable) -> Iterator[tuple]:
    """Start a process that owns a network; yield it and what it made; always reap it."""
    with open(tmp_path / 'owner.err', 'wb') as err:
        owner = subprocess.Popen([sys.executable, '-c', OWNER], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        line = owner.stdout.readline()  # bounded by the owner's own bounded waits
        if not line:
            owner.wait(timeout=30)
            text = (tmp_path / 'owner.err').read_text()
            if 'NetnsUnavailable' in text:
                no_netns(text.strip().splitlines()[-1])
            pytest.fail(f'the owner failed: {text[-2000:]}')
        yield owner, json.loads(line)
    finally:
        if owner.poll() is None:
            owner.kill()
        owner.wait(timeout=30)
        owner.stdin.close()
        owner.stdout.close()
        remove_stale()


def test_sigterm_of_the_owner_deletes_everything(tmp_path: Path, no_netns: Callable) -> None:
    with _owner(tmp_path, no_netns) as (owner, info):
        assert all((NETNS_DIR / n).exists() for n in info['names'])
        owner.send_signal(signal.SIGTERM)
        assert owner.wait(timeout=30) == 128 + signal.SIGTERM
        assert not any((NETNS_DIR / n).exists() for n in info['names'])
        assert _gone(info['pid'])


def test_remove_stale_cleans_up_after_a_sigkilled_owner(
        tmp_path: Path, no_netns: Callable) -> None:
    with _owner(tmp_path, no_netns) as (owner, info):
        owner.kill()  # no cleanup is possible: the namespaces and the node stay
        owner.wait(timeout=30)
        assert all((NETNS_DIR / n).exists() for n in info['names'])
        assert not _gone(info['pid'])
        removed = remove_stale()
        assert set(info['names']) <= set(removed)
        assert not any((NETNS_DIR / n).exists() for n in info['names'])
        # Killed by pid; the kernel ends a SIGKILLed process soon, not at once.
        deadline = time.monotonic() + 30.0
        while not _gone(info['pid']) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _gone(info['pid'])


def test_run_on_hosts_places_each_command_on_its_host(tmp_path: Path, domain_id: int,
                                                      no_netns: Callable) -> None:
    sleeper = [sys.executable, '-c', 'import time; time.sleep(120)']
    try:
        run = run_on_hosts([[sleeper, sleeper], [sleeper], [sleeper]], domain_id=domain_id,
                           log_dir=tmp_path, names=[['sim', 'planner'], ['agent_0'],
                                                    ['agent_1']])
    except NetnsUnavailable as err:
        no_netns(err)
    with run:
        assert [[p.name for p in host] for host in run.processes] == [
            ['sim', 'planner'], ['agent_0'], ['agent_1']]
        for h, host in enumerate(run.processes):
            for proc in host:
                assert proc.namespace == run.network.names[h] and proc.in_namespace()
                assert proc.domain_id == domain_id
        everything = run.all()
    assert not any(p.running() for p in everything) and run.network.exists() == []
    with pytest.raises(ValueError, match='shape'):
        run_on_hosts([[sleeper]], domain_id=domain_id, names=[['a', 'b']])
