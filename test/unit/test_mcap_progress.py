"""
GrowingLog (io/mcap_progress.py): how far a run log being written has got.

GrowingLog (io/mcap_progress.py): how far a run log being written has got, from its chunk
headers, for run's progress bar.
"""
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.io.mcap.progress import GrowingLog
from rl_attack_control.io.scenarios import scenario_dir
from rl_attack_control.io.simulated_run import simulate_to_mcap


def test_growing_log_follows_a_log_as_it_is_written(tmp_path):
    log = tmp_path / 'run.mcap'
    simulate_to_mcap(load_scenario(scenario_dir() / 'paper_manipulator.yaml',
                                   ['timing.period=0.01']), log)
    data = log.read_bytes()
    growing = tmp_path / 'growing.mcap'
    watcher = GrowingLog(growing)
    assert watcher.poll() is None                 # no file yet
    growing.write_bytes(data[:5])
    assert watcher.poll() is None                 # not even the magic
    seen = []
    for cut in range(8, len(data), len(data) // 7):
        growing.write_bytes(data[:cut])           # a chunk cut in the middle: read again later
        seen.append(watcher.poll())
    growing.write_bytes(data)
    final = watcher.poll()
    assert watcher.ended
    # 20 s at 0.01 s: the last stamped messages are those of step 2000 (the final state)
    assert final[0] == 0 and final[1] == 20_000_000_000
    latest = [span[1] for span in seen if span is not None]
    assert latest == sorted(latest) and latest and latest[0] < final[1]
    assert GrowingLog(log).poll() == final        # one pass over the whole file
