"""
The ROS 2 node suite (SPEC §2): thin rclpy shells around :mod:`rl_attack_control.core`.

One module per executable, each with ``main(args=None)``: :mod:`.plant`, :mod:`.controller`,
:mod:`.attacker`, :mod:`.recorder`, :mod:`.replay`, :mod:`.detector` (SPEC §8). What they
share: :mod:`.base` (``SuiteNode``: publishing, counting, validation; ``CommandingNode``: the
zero effort of a controller or attacker that stops), :mod:`.parameters`,
:mod:`.discovery` (discovery waits, acknowledgements), :mod:`.peers` and :mod:`.step_gate` (plain
classes, no rclpy),
:mod:`.diagnostics` (safety counts, ``/diagnostics``), :mod:`.process` (executor, clean shutdown,
exit codes), :mod:`.player` (what a replay publishes when). Message layouts are in
:mod:`rl_attack_control.protocol.messages`; topic names in :mod:`..protocol.wire`.

Topics (names in code are relative, so ``--ros-args -r`` remaps them; absolute names below for
the root namespace; the attacker enters by remapping the controller only)::

    node        publishes                                   subscribes
    plant       /clock, /joint_states, /plant/timing        /effort_controller/commands,
                                                            /plant/adversarial_input
    controller  /controller/diagnostics, /controller/weights, /joint_states
                /controller/reference,                      (-> /attacker/joint_states)
                /effort_controller/commands
                (-> /controller/commands)
    attacker    /attacker/joint_states,                     /joint_states, /controller/commands,
                /effort_controller/commands,                /controller/diagnostics (worst_case)
                /plant/adversarial_input, /attacker/injected
    recorder    (MCAP file)                                 every topic of the run, raw
    detector    /detector/detection                         the controller's links
                (and /controller/detection: the controller's own, with a detection block)
    every node  ~/sent_counts, ~/rejected

QoS: data and control links reliable, volatile, keep_last 1000
(:data:`..protocol.qos.CONTROL_QOS`); bookkeeping (``~/sent_counts``, ``~/rejected``,
``/plant/timing``) reliable, transient_local,
keep_last 1 (:data:`..protocol.qos.LATCHED_QOS`). The recorder requests reliable (best effort
when a publisher offers only that) with depth 10000 (a flood from elsewhere shares that history),
transient_local for bookkeeping topics.

Lockstep step k: plant publishes /joint_states (stamp k T), then /clock -> [attacker: sensor
chain -> /attacker/joint_states] -> controller: ``Controller.step(k, x)``, publishes the
command tagged ``step:k``, then diagnostics, weights, reference (diagnostics first when a
``worst_case`` attack reads them) -> [attacker: actuator and beta chains ->
/effort_controller/commands, /plant/adversarial_input, /attacker/injected] -> plant:
``PlantSimulator.advance`` -> step k + 1. Exactly one message per link per step.

End of a run: after N = duration / T steps the plant publishes the final JointState (step N;
the controller and attacker do not step on it), its ``/plant/timing`` and final
``~/sent_counts`` (``done`` = 1) and exits 0. The attacker forwards the final state unchanged,
the controller publishes the final weights (``/controller/weights`` of step N), and each exits 0
after its final ``~/sent_counts``. Every node waits (up to ``ack_timeout``) for its reliable
readers to acknowledge before exiting. The recorder, given ``expect_nodes``, closes the MCAP
and exits 0 once every expected node has reported done and every data topic has been received
as often as its publisher reports sending it (exit 1 after ``finish_timeout`` if not).
"""
