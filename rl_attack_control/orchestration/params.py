"""
The params file of each node of a run.

The resolved scenario and the discovery expectations of the graph (``wait_for_subscribers``:
how many subscriptions each publisher must have matched before the run starts).
"""
from __future__ import annotations

from pathlib import Path

import yaml

from ..protocol import wire


NODES = ('recorder', 'controller', 'attacker', 'plant')


START_ORDER = ('recorder', 'controller', 'attacker', 'plant')


CONTROLLER_REMAPS = {'joint_states': wire.TAMPERED_JOINT_STATES,
                     'effort_controller/commands': wire.CONTROLLER_COMMANDS}


def run_topics(attacked: bool, detection: bool = False):
    """Every topic a run records (``detection``: the scenario has a detection block)."""
    topics = [wire.CLOCK, wire.JOINT_STATES, wire.COMMANDS, wire.REFERENCE, wire.WEIGHTS,
              wire.DIAGNOSTICS, wire.DETECTION if detection else None,
              wire.ADVERSARIAL_INPUT if attacked else None,
              wire.TAMPERED_JOINT_STATES if attacked else None,
              wire.CONTROLLER_COMMANDS if attacked else None, wire.INJECTED if attacked else None,
              '/plant/timing', '/diagnostics']
    nodes = ['/plant', '/controller'] + (['/attacker'] if attacked else [])
    for node in nodes:
        topics += [f'{node}/sent_counts', f'{node}/rejected']
    topics += ['/plant/safety', '/controller/safety']
    return [t for t in topics if t], nodes


#: how far below the loop's SCHED_FIFO priority the recorder runs (run --realtime-priority)
RECORDER_PRIORITY_BELOW = 10


def recorder_priority(loop_priority: int) -> int:
    """Return the recorder's SCHED_FIFO priority under a loop at ``loop_priority`` (0: none)."""
    if loop_priority <= 1:
        return 0
    return max(1, int(loop_priority) - RECORDER_PRIORITY_BELOW)


def node_parameters(scenario: dict, attacked: bool, mcap_path: Path, metadata: dict,
                    executor: str | None = None, observers: int = 0,
                    realtime_priority: int = 0):
    """
    ROS parameters of each node of a run (the contents of the generated params files).

    ``executor`` sets the loop nodes' ``executor`` parameter (None: the nodes' default; the
    recorder always keeps its own, see nodes/recorder.py). ``observers``: subscribers outside the
    suite (a detector, rqt, ``ros2 topic echo``) that every control link (plant/controller/attacker
    state and command publishers) must have matched, on top of the suite's, before the first step
    (``run --observers``). ``realtime_priority``: the loop nodes' (plant, controller, attacker)
    ``realtime_priority`` parameter (``run --realtime-priority``; SCHED_FIFO in realtime mode, see
    nodes/process.py); the recorder then runs under SCHED_FIFO :data:`RECORDER_PRIORITY_BELOW`
    below them (:func:`recorder_priority`), niceness 0, so that it gets the CPU the loop leaves
    before anything else on the machine.
    """
    text = yaml.safe_dump(scenario, sort_keys=False)
    mode = scenario['timing']['mode']
    common = {'scenario': text, 'mode': mode, 'discovery_timeout': 60.0}
    loop = dict(common)                  # plant, controller, attacker
    if executor is not None:
        loop['executor'] = executor
    if realtime_priority:
        loop['realtime_priority'] = int(realtime_priority)
        # the recorder: SCHED_FIFO below the loop, so that the loop preempts it and nothing
        # else on the machine does (a starved recorder loses whole stretches of every topic)
        common = dict(common, niceness=0, realtime_priority=recorder_priority(realtime_priority))
    detection = scenario.get('detection') is not None
    topics, nodes = run_topics(attacked, detection)
    # a control link's readers: its consumer, the recorder, ...
    link = 2 + int(observers)
    # how many subscriptions each publisher must have matched before the run starts
    # (the recorder subscribes to everything; see nodes/common.py for the causal chain)
    # /clock: the recorder, in lockstep (a realtime plant publishes none)
    clock = ['/clock=1'] if mode == 'lockstep' else []
    if attacked:
        plant_wait = [f'joint_states={link}', *clock, '/diagnostics=1']   # attacker, recorder
        worst = any(a['type'] == 'worst_case' for a in scenario['attack'])
        # effort_controller/commands -> /controller/commands: attacker, recorder;
        # ~/diagnostics: the attacker reads it for worst_case
        controller_wait = [f'effort_controller/commands={link}',
                           f'~/diagnostics={2 if worst else 1}',
                           '~/weights=1', '~/reference=1', '/diagnostics=1']
        attacker_wait = [f'~/joint_states={link}', f'effort_controller/commands={link}',
                         f'plant/adversarial_input={link}', '~/injected=1']
    else:
        plant_wait = [f'joint_states={link}', *clock, '/diagnostics=1']   # controller, recorder
        controller_wait = [f'effort_controller/commands={link}', '~/diagnostics=1', '~/weights=1',
                           '~/reference=1', '/diagnostics=1']
        attacker_wait = []
    if detection:
        controller_wait.append('~/detection=1')                  # the recorder
    params = {
        'plant': dict(loop, wait_for_subscribers=plant_wait, expect_adversarial_input=attacked,
                      step_timeout=60.0),
        'controller': dict(loop, wait_for_subscribers=controller_wait),
        'recorder': dict(common, output=str(mcap_path), topics=topics, expect_nodes=nodes,
                         finish_timeout=10.0, metadata=yaml.safe_dump(metadata)),
    }
    if attacked:
        params['attacker'] = dict(loop, wait_for_subscribers=attacker_wait)
    return params
