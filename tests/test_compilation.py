"""The engine compiles once per table shape: later chunks, sweep points and seeds reuse it."""



from mcres.sim.model import Model
from mcres.sim.simulator import Simulator

#: A chunk size no other test uses, so the first chunk here traces the program afresh.
CHUNK = 192




def test_later_chunks_sweep_points_and_seeds_are_not_traced_again(uh_config, traces):
    model = Model(uh_config.with_run(trials=3 * CHUNK))
    simulator = Simulator(model, chunk_size=CHUNK)
    simulator.run_point(0, CHUNK, seed=0)  # one chunk: the program is traced here
    assert traces.count("run_chunk") == 1
    simulator.run_point(0, 3 * CHUNK, seed=0)  # two more chunks of the same point
    simulator.run_point(5, 3 * CHUNK, seed=0)  # another sweep point (traced parameters)
    simulator.run_point(2, 2 * CHUNK, seed=7)  # another seed
    assert traces.count("run_chunk") == 1, traces.names


def test_a_second_simulator_of_the_same_shapes_reuses_the_program(uh_config, traces):
    Simulator(Model(uh_config), chunk_size=CHUNK).run_point(1, CHUNK, seed=0)
    before = traces.count("run_chunk")
    Simulator(Model(uh_config), chunk_size=CHUNK).run_point(3, CHUNK, seed=1)
    assert traces.count("run_chunk") == before <= 1, traces.names
