"""
Benchmark the loop rate of the ROS node suite in lockstep and realtime mode.

Loop rate of the ROS node suite (issue 3): how close lockstep comes to what rclpy over DDS can
do on this machine, and what realtime mode holds at 100, 500 and 1000 Hz.

Parts (each printed as it finishes; ``--json`` writes everything):

(a) **ping-pong floor.** Two processes of this script, spun exactly as the nodes are
    (:func:`rl_attack_control.nodes.process.make_executor`, ``spin_once(timeout_sec=0.1)`` in a
    loop), the control links' QoS (``CONTROL_QOS``: reliable, volatile, keep_last) and message
    types: ``ping`` publishes a JointState (as the plant publishes ``joint_states``), ``pong``
    answers each with a Float64MultiArray (as the controller answers with its command), and the
    next ping leaves when the answer is back. Round trips per second over ``--round-trips``
    (default 3000) after 200 warm-up ones. Messages are reused (no per-message Python work):
    this is the best rclpy does for one request/answer between two processes.

    **Model of the floor.** One lockstep step of the suite is that round trip (plant -> controller
    -> plant) with the recorder listening to both links: four message deliveries (state to the
    controller and the recorder, command to the plant and the recorder) where the ping-pong has
    two. On a 2-core machine shared by three busy processes the cost of a delivery (publish,
    transport, wake-up, take, callback) is CPU time wherever it is spent, so the model is
    *floor = ping-pong round trips/s / 2*, and the goal is *lockstep steps/s >= 0.9 floor*.
    Two measured variants show how good the model is and where the suite's own time goes:
    ``ping-pong + listener`` (a third process subscribes, raw, to both topics as the recorder
    does: the four-delivery loop measured, not modelled) and ``suite message pattern`` (the
    listener, plus every extra message of a real step: the plant's ``/clock``, the controller's
    ``~/diagnostics``, ``~/weights``, ``~/reference``, sent after the answer: 6 publications and
    8 deliveries a step, no control or plant computation). And ``lockstep without recorder``:
    the real plant and controller nodes alone (started as ``run`` starts them), which shows what
    the recorder's per-message work costs the loop on a 2-core machine.

(b) **lockstep.** ``rl-attack-control run config/scenarios/paper_manipulator.yaml --set
    timing.period=0.001 --set timing.duration=D`` (``--lockstep-duration``, default 5 s of
    simulated time = 5000 steps), recorder on, once per executor of the loop's nodes
    (``RL_ATTACK_CONTROL_EXECUTOR``: ``events`` and ``single_threaded``; the recorder always runs
    its own default, the SingleThreadedExecutor, for the source timestamps); steps/s is the run's
    ``timing.steps_per_second``, which the plant measures from its first step (start-up and
    discovery excluded). Each run is bracketed by two ping-pongs of the same executor and its
    ratio is taken against the mean of the two: on a shared machine the floor itself moves by a
    factor of two within minutes. The rounds are repeated (``--repeats``, default 3): read the
    median and the spread, not one number.

(c) **realtime** (issue 14). The same scenario with ``timing.mode=realtime`` at 100, 500 and
    1000 Hz (``--rates``), ``--duration`` seconds each (default 20; ``make bench`` passes
    ``LOOP_RATE_DURATION`` = 10 s to keep the suite short), recorder on, with normal scheduling
    and with ``run --realtime-priority P`` (``--realtime-priority``, default 50), ``--repeats``
    rounds (default 3): loop latency p50/p99/max (plant: state published -> that step's command
    received), deadline misses (periods that ended without their command) and whether the
    recorder got the control links whole (the metrics' ``recorder.control_links_complete``; a
    run whose recorder lost a state or a command fails, and is timed from the plant's record in
    its log). **Realtime floor**, measured right before each run with the same scheduling: the
    ping-pong (+ listener) with the ping sent from a timer at that rate instead of on each
    answer (``--timer-rate``), so latency and misses are counted exactly as the plant counts
    them, with no control, plant or recording work: what rclpy, DDS and this machine's scheduler
    allow at that rate. The table (:func:`realtime_table`) gives each figure's median over the
    rounds and its range; ``--write`` puts it into docs/performance.md between
    ``<!-- loop-rate:begin -->`` and ``<!-- loop-rate:end -->``. Goal (:func:`realtime_goal`): at
    1 kHz under the priority, the control links complete in every run, p99 <= 1 ms and deadline
    misses <= the floor's + 1 % of the steps, in the medians.

(d) **executors.** The ping-pongs and lockstep runs are measured with the EventsExecutor
    (``rclpy.experimental``, the nodes' default) and the SingleThreadedExecutor (``--executors``);
    realtime with the EventsExecutor (``--realtime-executors events single_threaded`` for both).

A run whose recorder reports lost messages is still timed (from the plant's ``/plant/timing`` in
the closed, incomplete MCAP) and flagged ``run failed``. The ROS domain is ``$ROS_DOMAIN_ID``
(else one picked at random in 150..180), discovery localhost only; the scenario and this
checkout's ``rl_attack_control`` are used wherever the script is started from.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import random
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'scenarios' / 'paper_manipulator.yaml'
WARMUP = 200
PERFORMANCE = ROOT / 'docs' / 'performance.md'
TABLE_BEGIN, TABLE_END = '<!-- loop-rate:begin -->', '<!-- loop-rate:end -->'
GOAL_RATE, GOAL_P99_MS, GOAL_EXTRA_MISSES = 1000, 1.0, 0.01


# ---------------------------------------------------------------------------- ping-pong roles

def role_main(args) -> int:
    """One process of the ping-pong (``--role ping|pong|listener``); ping prints a JSON line."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from rl_attack_control.nodes.process import (ensure_fastdds_profile, for_each_thread,
                                                 make_executor)
    from rl_attack_control.orchestration.params import recorder_priority
    from rl_attack_control.protocol.qos import CONTROL_QOS

    ensure_fastdds_profile()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f'loop_rate_{args.role}')
    executor = make_executor(args.executor)
    executor.add_node(node)
    # as the nodes' realtime_priority does; the listener, like run's recorder, below them
    priority = recorder_priority(args.fifo) if args.role == 'listener' else args.fifo
    if priority:
        param = os.sched_param(priority)
        _, error = for_each_thread(lambda t: os.sched_setscheduler(t, os.SCHED_FIFO, param))
        if error is not None:
            raise error
    # the timer-driven variant (--timer-rate) sends one ping a period for --duration seconds
    total = int(round(args.duration * args.timer_rate)) if args.timer_rate else \
        WARMUP + args.round_trips
    extra = args.pattern == 'suite'
    state = {'n': 0, 'done': False, 't0': None, 't1': None, 'rtt': []}

    def float_array(size):
        msg = Float64MultiArray()
        msg.data = [0.0] * size
        return msg

    if args.role == 'pong':
        reply_pub = node.create_publisher(Float64MultiArray, 'loop_rate/pong', CONTROL_QOS)
        extras = []
        # the controller's other topics: diagnostics, weights (3 x 12 + step), reference
        if extra:
            extras = [(node.create_publisher(Float64MultiArray, 'loop_rate/diagnostics',
                                             CONTROL_QOS), float_array(17)),
                      (node.create_publisher(Float64MultiArray, 'loop_rate/weights',
                                             CONTROL_QOS), float_array(37)),
                      (node.create_publisher(JointState, 'loop_rate/reference', CONTROL_QOS),
                       JointState(name=['joint1'], position=[0.0], velocity=[0.0]))]
        reply = float_array(1)

        def on_ping(msg):
            reply.data[0] = msg.position[0]
            reply_pub.publish(reply)
            for pub, m in extras:
                pub.publish(m)
            state['n'] += 1
            if state['n'] >= total:
                state['done'] = True

        node.create_subscription(JointState, 'loop_rate/ping', on_ping, CONTROL_QOS)
        pubs = [reply_pub] + [p for p, _ in extras]
    elif args.role == 'listener':
        topics = [('loop_rate/ping', JointState), ('loop_rate/pong', Float64MultiArray)]
        if extra:
            topics += [('loop_rate/clock', Clock), ('loop_rate/diagnostics', Float64MultiArray),
                       ('loop_rate/weights', Float64MultiArray),
                       ('loop_rate/reference', JointState)]
        counts = {}

        def listen(topic):
            def callback(data):
                counts[topic] = counts.get(topic, 0) + 1
                if counts.get('loop_rate/pong', 0) >= total:
                    state['done'] = True
            return callback

        for topic, cls in topics:
            node.create_subscription(cls, topic, listen(topic), CONTROL_QOS, raw=True)
        pubs = []
    else:   # ping
        ping_pub = node.create_publisher(JointState, 'loop_rate/ping', CONTROL_QOS)
        clock_pub = node.create_publisher(Clock, 'loop_rate/clock', CONTROL_QOS) if extra else None
        ping = JointState(name=['joint1'], position=[0.0], velocity=[0.0], effort=[0.0])
        clock = Clock()
        sent = {'t': 0.0}

        def send():
            ping.position[0] = float(state['n'])
            sent['t'] = time.perf_counter()
            ping_pub.publish(ping)
            if clock_pub is not None:
                clock_pub.publish(clock)

        def on_answer(_msg):
            now = time.perf_counter()
            state['n'] += 1
            if state['n'] > WARMUP:
                state['rtt'].append(now - sent['t'])
            if state['n'] == WARMUP:
                state['t0'] = now
            if state['n'] >= total:
                state['t1'] = now
                state['done'] = True
                return
            send()

        if args.timer_rate:
            # realtime floor: a ping every period from a timer, as the plant's realtime timer
            # sends states; a period that ends before its own answer came back is a deadline miss
            period = 1.0 / args.timer_rate
            rt = {'sent': {}, 'answered': set(), 'misses': 0, 'ticks': 0}

            def on_timed_answer(msg):
                now = time.perf_counter()
                index = int(msg.data[0])
                if index in rt['sent'] and index not in rt['answered']:
                    rt['answered'].add(index)
                    state['rtt'].append(now - rt['sent'][index])

            def tick():
                if state['done']:
                    return
                index = rt['ticks']
                if index and index - 1 not in rt['answered']:
                    rt['misses'] += 1
                if index == 0:
                    state['t0'] = time.perf_counter()
                if index >= total:
                    state['t1'] = time.perf_counter()
                    state['done'] = True
                    return
                rt['ticks'] += 1
                state['n'] = index
                rt['sent'][index] = time.perf_counter()
                send()

        sub = node.create_subscription(Float64MultiArray, 'loop_rate/pong',
                                       on_timed_answer if args.timer_rate else on_answer,
                                       CONTROL_QOS)
        readers = 1 + args.listeners
        deadline = time.monotonic() + 30.0
        while (ping_pub.get_subscription_count() < readers or sub.get_publisher_count() < 1) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        # the pong's answer link and the listener's subscriptions must be matched as well
        spin_until = time.monotonic() + 1.0
        while time.monotonic() < spin_until:
            executor.spin_once(timeout_sec=0.05)
        if args.timer_rate:
            node.create_timer(period, tick)
        else:
            send()
        pubs = [ping_pub] + ([clock_pub] if clock_pub else [])
    deadline = time.monotonic() + args.timeout
    while not state['done'] and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    if args.role == 'ping' and args.timer_rate and state['t1'] is not None:
        import numpy as np
        rtt = np.asarray(state['rtt']) * 1e3
        print(json.dumps({
            'rate': args.timer_rate, 'periods': rt['ticks'],
            'steps_per_second': rt['ticks'] / (state['t1'] - state['t0']),
            'latency_ms': {'p50': float(np.percentile(rtt, 50)),
                           'p99': float(np.percentile(rtt, 99)),
                           'max': float(rtt.max())},
            'deadline_misses': rt['misses']}))
    elif args.role == 'ping':
        if state['t1'] is None:
            print(json.dumps({'error': f"only {state['n']} of {total} round trips"}))
        else:
            rtt = sorted(state['rtt'])
            print(json.dumps({
                'round_trips_per_second': args.round_trips / (state['t1'] - state['t0']),
                'rtt_p50_ms': 1e3 * rtt[len(rtt) // 2],
                'rtt_p99_ms': 1e3 * rtt[min(len(rtt) - 1, int(0.99 * len(rtt)))]}))
    for pub in pubs:
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=2.0))
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def env_for_children(domain_id: int):
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        env['AMENT_PREFIX_PATH'] = os.pathsep.join([sys.prefix, *prefixes])
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), *[p for p in env.get('PYTHONPATH', '').split(
        os.pathsep) if p]])
    return env


def pingpong(executor: str, round_trips: int, domain_id: int, listener=False, pattern='plain',
             timeout=120.0, timer_rate=0, duration=0.0, fifo=0) -> dict:
    """
    Run one ping-pong (2 or 3 processes); returns ping's JSON result.

    With ``timer_rate`` the ping is sent from a timer at that rate for ``duration`` s (the realtime
    floor); with ``fifo`` ping and pong run under SCHED_FIFO at that priority, the listener, like
    run's recorder, below it (:func:`rl_attack_control.orchestration.params.recorder_priority`).
    """
    env = env_for_children(domain_id)
    me = [sys.executable, str(Path(__file__).resolve()), '--executor', executor,
          '--round-trips', str(round_trips), '--pattern', pattern, '--timeout', str(timeout),
          '--timer-rate', str(timer_rate), '--duration', str(duration), '--fifo', str(fifo)]
    procs = []
    try:
        if listener:
            procs.append(subprocess.Popen(me + ['--role', 'listener'], env=env,
                                          stdout=subprocess.DEVNULL))
        procs.append(subprocess.Popen(me + ['--role', 'pong'], env=env, stdout=subprocess.DEVNULL))
        try:
            ping = subprocess.run(me + ['--role', 'ping', '--listeners', str(int(listener))],
                                  env=env, capture_output=True, text=True, timeout=timeout + 30)
        except subprocess.TimeoutExpired:
            # seen once in many hundred: a ping whose spin never returned; the round is lost,
            # not the benchmark
            return {'error': f'ping did not finish in {timeout + 30:g} s'}
        lines = [ln for ln in ping.stdout.splitlines() if ln.startswith('{')]
        result = json.loads(lines[-1]) if lines else {'error': ping.stderr[-500:]}
    finally:
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return result


# ------------------------------------------------------------------------- rl-attack-control run

def suite_run(executor: str, overrides, domain_id: int, timeout: float, priority=0) -> dict:
    """
    Run ``rl-attack-control run`` of paper_manipulator with ``overrides``.

    Returns the metrics' timing.
    """
    env = env_for_children(domain_id)
    env['RL_ATTACK_CONTROL_EXECUTOR'] = executor
    with tempfile.TemporaryDirectory(prefix='loop_rate_') as tmp:
        out, metrics = Path(tmp) / 'run.mcap', Path(tmp) / 'metrics.json'
        cmd = [sys.executable, '-m', 'rl_attack_control.cli', 'run', str(SCENARIO),
               '--out', str(out), '--metrics', str(metrics), '--domain-id', str(domain_id),
               '--timeout', str(timeout), '--realtime-priority', str(priority)]
        for o in overrides:
            cmd += ['--set', o]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout + 60,
                              cwd=tmp)
        if proc.returncode == 0 and metrics.is_file():
            got = json.loads(metrics.read_text())
            recorder = got.get('recorder', {})
            return dict(got['timing'], lost=recorder.get('lost', {}),
                        control_links_complete=recorder.get('control_links_complete', True))
        missing = [ln.strip() for ln in proc.stderr.splitlines() if 'missing' in ln]
        timing = plant_timing(out) if out.is_file() else None
        if timing is None:
            tail = '\n'.join(proc.stderr.strip().splitlines()[-6:])
            return {'error': f'exit {proc.returncode}: {tail}'}
        # the loop ran to its end but the run failed (typically: the recorder lost messages);
        # the plant's own timing record is in the (closed, incomplete) MCAP
        timing['failed'] = (missing[0].split(']: ', 1)[-1] if missing
                            else f'exit {proc.returncode}')
        timing['control_links_complete'] = False
        return timing


def suite_without_recorder(executor: str, duration: float, domain_id: int, timeout=120.0) -> dict:
    """
    Run the lockstep plant and controller alone, to measure what the recorder costs.

    Lockstep plant + controller only (no recorder, started as ``run`` starts them): what the
    recorder costs the loop. Steps/s from the plant's final log line.
    """
    import re

    from rl_attack_control.orchestration.executables import executable
    env = env_for_children(domain_id)
    args = ['--ros-args', '-p', f'scenario_file:={SCENARIO}', '-p',
            f'overrides:=[timing.period=0.001,timing.duration={duration}]', '-p',
            f'executor:={executor}', '-p', 'discovery_timeout:=60.0']
    controller = subprocess.Popen(executable('controller') + args, env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        plant = subprocess.run(executable('plant') + args, env=env, capture_output=True, text=True,
                               timeout=timeout)
    finally:
        try:
            controller.wait(timeout=20)
        except subprocess.TimeoutExpired:
            controller.kill()
            controller.wait()
    found = re.search(r'done: (\d+) steps, ([0-9.]+) steps/s', plant.stdout + plant.stderr)
    if plant.returncode != 0 or not found:
        return {'error': f'plant exit {plant.returncode}'}
    return {'steps_per_second': float(found.group(2))}


def plant_timing(path: Path):
    """
    Return the ``/plant/timing`` record of a run log, in the metrics' ``timing`` layout.

    Or None.
    """
    try:
        from rl_attack_control.protocol import messages
        from rl_attack_control.io.mcap.reader import read_messages
        timing = None
        for rec in read_messages(path, ['/plant/timing']):
            s = messages.parse_sectioned(rec.msg, finite=False)
            timing = {k: float(v[0]) for k, v in s.items()}
    except Exception:
        return None
    if timing is None:
        return None
    return {'steps_per_second': timing.get('steps_per_second'),
            'latency_ms': {'p50': timing.get('latency_p50_ms'),
                           'p99': timing.get('latency_p99_ms'),
                           'max': timing.get('latency_max_ms')},
            'deadline_misses': int(timing.get('deadline_misses', 0))}


# ---------------------------------------------------------------------------- report

def fmt(value, spec='.0f'):
    return '-' if value is None else format(value, spec)


def lockstep_rounds(args, domain_id):
    """
    Run each lockstep run between two ping-pong floors of the same executor.

    Each lockstep run between two ping-pongs of the same executor: on a shared machine the
    floor moves by a factor of two within minutes, so it is measured right before and right
    after the run it is compared with, and the mean of the two is used.
    """
    rounds = []
    for r in range(args.repeats):
        row = {'pingpong': {}, 'lockstep': {}, 'floor': {}}
        for exe in args.executors:
            before = pingpong(exe, args.round_trips, domain_id)
            t = suite_run(exe, ['timing.period=0.001',
                                f'timing.duration={args.lockstep_duration}'],
                          domain_id, timeout=120 + 20 * args.lockstep_duration)
            after = pingpong(exe, args.round_trips, domain_id)
            rates = [v['round_trips_per_second'] for v in (before, after) if 'error' not in v]
            floor = statistics.mean(rates) / 2 if rates else None
            sps = t.get('steps_per_second')
            t['ratio'] = sps / floor if sps and floor else None
            row['pingpong'][exe] = {'before': before, 'after': after}
            row['floor'][exe] = floor
            row['lockstep'][exe] = t
        print(f'round {r + 1}: ' + '; '.join(
            f"{exe}: ping-pong {fmt(row['pingpong'][exe]['before'].get('round_trips_per_second'))}"
            f"/{fmt(row['pingpong'][exe]['after'].get('round_trips_per_second'))} round trips/s "
            f"-> floor {fmt(row['floor'][exe])} steps/s, lockstep "
            + (f"{fmt(t.get('steps_per_second'))} steps/s (ratio {fmt(t.get('ratio'), '.2f')})"
               + (f" [run failed: {t['failed']}]" if 'failed' in t else '')
               if 'error' not in t else f"FAILED ({t['error']})")
            for exe, t in row['lockstep'].items()), flush=True)
        rounds.append(row)
    return rounds


def variants(args, domain_id):
    out = {}
    for exe in args.executors:
        out[exe] = {
            'plain': pingpong(exe, args.round_trips, domain_id),
            'listener': pingpong(exe, args.round_trips, domain_id, listener=True),
            'suite': pingpong(exe, args.round_trips, domain_id, listener=True, pattern='suite'),
        }
        print(f'ping-pong ({exe}): ' + ', '.join(
            f"{name} {fmt(v.get('round_trips_per_second'))}/s (rtt p50 "
            f"{fmt(v.get('rtt_p50_ms'), '.3f')} p99 {fmt(v.get('rtt_p99_ms'), '.3f')} ms)"
            for name, v in out[exe].items()), flush=True)
        out[exe]['lockstep_without_recorder'] = t = suite_without_recorder(
            exe, args.lockstep_duration, domain_id)
        print(f"lockstep without recorder ({exe}): {fmt(t.get('steps_per_second'))} steps/s"
              + (f" FAILED ({t['error']})" if 'error' in t else ''), flush=True)
    return out


def fifo_allowed(priority):
    """Whether this process may use SCHED_FIFO at ``priority`` (tried in a child process)."""
    probe = ('import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(%d))' % priority)
    return subprocess.run([sys.executable, '-c', probe], capture_output=True).returncode == 0


def realtime(args, domain_id):
    """
    Run the realtime rounds of every rate, with and without the priority.

    ``--repeats`` rounds of every rate, each with normal scheduling and under the priority,
    each run right after its floor. -> {key: [{"floor": ..., executor: ...}, ...]}, key
    ``<rate>`` or ``<rate>@fifo<P>``.
    """
    out = {}
    priorities = [0]
    if args.realtime_priority:
        if fifo_allowed(args.realtime_priority):
            priorities.append(args.realtime_priority)
        else:
            print(f'SCHED_FIFO {args.realtime_priority} is not allowed here: realtime runs with '
                  'normal scheduling only', flush=True)
    if args.only_priority and len(priorities) > 1:
        priorities = priorities[1:]
    for round_ in range(args.repeats):
        for rate in args.rates:
            for prio in priorities:
                key = str(rate) if not prio else f'{rate}@fifo{prio}'
                sched = 'normal scheduling' if not prio else f'SCHED_FIFO {prio}'
                entry = {'floor': pingpong('events', 0, domain_id, listener=True,
                                           timer_rate=rate, duration=args.duration,
                                           timeout=60 + 2 * args.duration, fifo=prio)}
                floor = entry['floor']
                if 'error' in floor:
                    print(f'[{round_ + 1}] realtime floor {rate} Hz ({sched}): FAILED '
                          f"({floor['error']})", flush=True)
                else:
                    lat = floor['latency_ms']
                    print(f'[{round_ + 1}] realtime floor {rate:5d} Hz ({sched}, timer ping-pong '
                          f"+ listener, {args.duration:g} s): latency p50 {lat['p50']:.3f} p99 "
                          f"{lat['p99']:.3f} max {lat['max']:.3f} ms, deadline misses "
                          f"{floor['deadline_misses']} of {floor['periods']}", flush=True)
                for exe in args.realtime_executors:
                    t = suite_run(exe, ['timing.mode=realtime', f'timing.period={1.0 / rate!r}',
                                        f'timing.duration={args.duration}'], domain_id,
                                  timeout=120 + 2 * args.duration, priority=prio)
                    entry[exe] = t
                    if 'error' in t:
                        print(f'[{round_ + 1}] realtime {rate} Hz ({exe}, {sched}): FAILED '
                              f"({t['error']})", flush=True)
                        continue
                    lat = t['latency_ms']
                    steps = int(round(args.duration * rate))
                    lost = t.get('lost') or {}
                    print(f'[{round_ + 1}] realtime {rate:5d} Hz ({exe}, {sched}, '
                          f"{args.duration:g} s): latency p50 {fmt(lat['p50'], '.3f')} p99 "
                          f"{fmt(lat['p99'], '.3f')} max {fmt(lat['max'], '.3f')} ms, deadline "
                          f"misses {t['deadline_misses']} of {steps}, "
                          f"{fmt(t.get('steps_per_second'), '.1f')} steps/s"
                          + (f', recorder lost {lost}' if lost else '')
                          + (f" [run failed: {t['failed']}]" if 'failed' in t else ''),
                          flush=True)
                out.setdefault(key, []).append(entry)
    return out


def spread(values, spec):
    """'median (min-max)' of the values that are there, '-' without any."""
    values = [v for v in values if v is not None]
    if not values:
        return '-'
    median = format(statistics.median(values), spec)
    if len(values) == 1:
        return median
    return f'{median} ({format(min(values), spec)}–{format(max(values), spec)})'


def _figures(entries, part):
    """(p50s, p99s, misses, steps/s) of one part ("floor" or an executor) over the rounds."""
    runs = [e.get(part) or {} for e in entries]
    runs = [r for r in runs if 'error' not in r and r.get('latency_ms')]
    lat = [r['latency_ms'] for r in runs]
    return ([v['p50'] for v in lat], [v['p99'] for v in lat],
            [r.get('deadline_misses') for r in runs], [r.get('steps_per_second') for r in runs])


def realtime_table(results, duration, executor='events'):
    """
    Format the realtime table of docs/performance.md.

    The realtime table of docs/performance.md: one row a rate and scheduling, each figure
    the median over the rounds and its range.
    """
    lines = [f'Realtime, recorder on, {duration:g} s a run; median (range) over the rounds; the '
             'floor is the timer-driven ping-pong measured right before each run.',
             '',
             '| rate | scheduling | rounds | floor p50 / p99 ms | floor misses | `run` p50 / p99 '
             'ms | `run` misses | `run` steps/s | control links complete |',
             '|---|---|---|---|---|---|---|---|---|']
    for key, entries in results.items():
        rate, _, prio = key.partition('@fifo')
        steps = int(round(duration * int(rate)))
        f50, f99, fmiss, _ = _figures(entries, 'floor')
        r50, r99, rmiss, rsps = _figures(entries, executor)
        complete = sum(1 for e in entries if (e.get(executor) or {}).get('control_links_complete'))
        label = f'{int(rate) // 1000} kHz' if int(rate) >= 1000 else f'{rate} Hz'
        lines.append(
            f"| {label} | {'SCHED_FIFO ' + prio if prio else 'normal'} | {len(entries)} | "
            f"{spread(f50, '.2f')} / {spread(f99, '.2f')} | {spread(fmiss, '.0f')} of {steps} | "
            f"{spread(r50, '.2f')} / {spread(r99, '.2f')} | {spread(rmiss, '.0f')} | "
            f"{spread(rsps, '.1f')} | {complete} of {len(entries)} |")
    return lines


def realtime_goal(results, duration, priority, executor='events'):
    """Whether the issue's goal is met at 1 kHz under ``priority``, and a line saying so."""
    entries = results.get(f'{GOAL_RATE}@fifo{priority}')
    if not entries:
        return None, f'goal: no 1 kHz run under SCHED_FIFO {priority}'
    steps = int(round(duration * GOAL_RATE))
    _, f99, fmiss, _ = _figures(entries, 'floor')
    _, r99, rmiss, _ = _figures(entries, executor)
    complete = sum(1 for e in entries if (e.get(executor) or {}).get('control_links_complete'))
    if not r99 or not fmiss or not rmiss:
        return False, 'goal: not met (no timed run, or no floor)'
    p99, misses = statistics.median(r99), statistics.median(rmiss)
    allowed = statistics.median(fmiss) + GOAL_EXTRA_MISSES * steps
    met = complete == len(entries) and p99 <= GOAL_P99_MS and misses <= allowed
    return met, (f'goal at 1 kHz, SCHED_FIFO {priority}: control links complete in {complete} of '
                 f'{len(entries)} runs (all), p99 {p99:.2f} ms (<= {GOAL_P99_MS:g}), misses '
                 f'{misses:g} (<= floor {statistics.median(fmiss):g} + 1 % = {allowed:g}): '
                 + ('met' if met else 'NOT met'))


def write_table(lines, path=PERFORMANCE):
    """
    Put ``lines`` between the loop-rate markers of ``path``.

    Put ``lines`` between the loop-rate markers of ``path`` (a section of its own, appended,
    when the file has no markers yet; the file is created when missing).
    """
    block = '\n'.join([TABLE_BEGIN, *lines, TABLE_END])
    text = path.read_text() if path.is_file() else '# Performance\n'
    if TABLE_BEGIN in text and TABLE_END in text:
        head, rest = text.split(TABLE_BEGIN, 1)
        _, tail = rest.split(TABLE_END, 1)
        text = head + block + tail
    else:
        text = text.rstrip('\n') + '\n\n## Realtime loop rate (benchmarks/loop_rate.py)\n\n' \
            + block + '\n'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def commit():
    """Return the short commit of the tree measured ('?' outside a git checkout)."""
    got = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT, capture_output=True,
                         text=True)
    return got.stdout.strip() or '?'


def provenance(goal, results):
    """Return the line under the table: the goal's verdict, when, which commit, which machine."""
    m = results['measured']
    return (f"{goal}. Measured {m['date']} at commit {m['commit']}, {results['cpus']} CPU(s), "
            f"load {m['load_at_end']:.2f} at the end, rclpy {results['rclpy']}: "
            f"`python benchmarks/loop_rate.py {m['command']}`.")


def table_from(args) -> int:
    """Print the realtime table of an earlier ``--json`` file (and write it with ``--write``)."""
    results = json.loads(Path(args.table_from).read_text())
    if 'realtime' not in results or 'measured' not in results:
        print(f'{args.table_from}: no realtime results with their provenance in it',
              file=sys.stderr)
        return 2
    duration = results['args']['duration']
    exe = results['args']['realtime_executors'][0]
    table = realtime_table(results['realtime'], duration, exe)
    _, goal = realtime_goal(results['realtime'], duration, results['args']['realtime_priority'],
                            exe)
    print('\n'.join([*table, '', goal]))
    if args.write:
        write_table(table + ['', provenance(goal, results)])
        print(f'wrote the table into {PERFORMANCE}')
    return 0


def summary(rounds):
    lines = []
    exes = list(rounds[0]['lockstep']) if rounds else []
    for exe in exes:
        floors = [r['floor'][exe] for r in rounds if r['floor'][exe]]
        sps = [r['lockstep'][exe].get('steps_per_second') for r in rounds]
        sps = [v for v in sps if v]
        ratios = [r['lockstep'][exe].get('ratio') for r in rounds]
        ratios = [v for v in ratios if v]
        failed = sum(1 for r in rounds if 'error' in r['lockstep'][exe] or
                     'failed' in r['lockstep'][exe])
        if sps and ratios:
            lines.append(
                f'{exe}: floor (ping-pong / 2) median {statistics.median(floors):.0f} steps/s '
                f'(range {min(floors):.0f}-{max(floors):.0f}); lockstep median '
                f'{statistics.median(sps):.0f} steps/s (range {min(sps):.0f}-{max(sps):.0f}); '
                f'ratio to floor median {statistics.median(ratios):.2f} (range '
                f'{min(ratios):.2f}-{max(ratios):.2f}) [goal >= 0.9]'
                + (f'; {failed} run(s) failed' if failed else ''))
        else:
            lines.append(f'{exe}: every lockstep run failed')
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=' '.join(__doc__.split('\n\n')[0].split()))
    parser.add_argument('--duration', type=float,
                        default=float(os.environ.get('LOOP_RATE_DURATION', 20.0)),
                        help='seconds of each realtime run (default 20, or $LOOP_RATE_DURATION)')
    parser.add_argument('--lockstep-duration', type=float, default=5.0,
                        help='simulated seconds of each lockstep run at T = 1 ms (default 5)')
    parser.add_argument('--round-trips', type=int, default=3000)
    parser.add_argument('--repeats', type=int, default=3,
                        help='rounds of (ping-pong, lockstep) and of the realtime runs')
    parser.add_argument('--executors', nargs='+', default=['events', 'single_threaded'],
                        choices=['events', 'single_threaded'])
    parser.add_argument('--realtime-executors', nargs='+', default=['events'],
                        choices=['events', 'single_threaded'])
    parser.add_argument('--rates', nargs='+', type=int, default=[100, 500, 1000])
    parser.add_argument('--skip', nargs='+', default=[],
                        choices=['variants', 'lockstep', 'realtime'],
                        help='parts to leave out')
    parser.add_argument('--json', metavar='OUT.json', help='write every figure here')
    parser.add_argument('--write', action='store_true',
                        help=f'put the realtime table into {PERFORMANCE.relative_to(ROOT)} '
                             f'between {TABLE_BEGIN} and {TABLE_END}')
    # internal: one process of a ping-pong
    parser.add_argument('--role', choices=['ping', 'pong', 'listener'], help=argparse.SUPPRESS)
    parser.add_argument('--executor', default='events', help=argparse.SUPPRESS)
    parser.add_argument('--pattern', default='plain', choices=['plain', 'suite'],
                        help=argparse.SUPPRESS)
    parser.add_argument('--listeners', type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument('--timer-rate', type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument('--fifo', type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument('--realtime-priority', type=int, default=50, metavar='P',
                        help='realtime runs are made with normal scheduling and again with '
                             'run --realtime-priority P (SCHED_FIFO), floor alike, when this '
                             'machine allows SCHED_FIFO (default 50; 0: normal only)')
    parser.add_argument('--only-priority', action='store_true',
                        help='realtime runs under --realtime-priority only (the goal: ten 1 kHz '
                             'runs in a row)')
    parser.add_argument('--table-from', metavar='OUT.json',
                        help='print (and with --write, write) the realtime table of a --json file '
                             'of an earlier run instead of measuring')
    parser.add_argument('--timeout', type=float, default=120.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role:
        return role_main(args)

    if args.table_from:
        return table_from(args)
    domain_id = int(os.environ.get('ROS_DOMAIN_ID') or random.randint(150, 180))
    import rclpy
    try:
        from importlib.metadata import version
        rclpy_version = version('rclpy')
    except Exception:
        rclpy_version = getattr(rclpy, '__version__', '?')
    print(f'loop_rate: rclpy {rclpy_version}, {os.cpu_count()} CPU(s), '
          f'load {os.getloadavg()[0]:.2f}, '
          f'ROS_DOMAIN_ID={domain_id}', flush=True)
    results = {'rclpy': rclpy_version, 'cpus': os.cpu_count(), 'domain_id': domain_id,
               'args': {k: v for k, v in vars(args).items() if k not in ('role', 'executor')}}
    if 'variants' not in args.skip:
        results['variants'] = variants(args, domain_id)
    if 'lockstep' not in args.skip:
        results['rounds'] = lockstep_rounds(args, domain_id)
        results['summary'] = summary(results['rounds'])
        for line in results['summary']:
            print(line, flush=True)
    if 'realtime' not in args.skip:
        results['realtime'] = realtime(args, domain_id)
        exe = args.realtime_executors[0]
        table = realtime_table(results['realtime'], args.duration, exe)
        met, goal = realtime_goal(results['realtime'], args.duration, args.realtime_priority, exe)
        results['realtime_goal'] = {'met': met, 'text': goal}
        print('\n'.join(['', *table, '', goal]), flush=True)
        results['measured'] = {'date': time.strftime('%Y-%m-%d', time.gmtime()),
                               'commit': commit(), 'load_at_end': os.getloadavg()[0],
                               'command': ' '.join(argv if argv is not None else sys.argv[1:])}
        if args.write:
            write_table(table + ['', provenance(goal, results)])
            print(f'wrote the table into {PERFORMANCE}')
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
