"""Islands of the post-fault network (plant_server.case.islands) on the IEEE 39-bus case."""
from plant_server.case import island_generators, islands, load_case


def test_trip_16_19_cuts_off_generators_4_and_5():
    c = load_case()
    parts = islands(c, [[16, 19]])
    assert parts == [sorted(set(range(1, 40)) - {19, 20, 33, 34}), [19, 20, 33, 34]]
    assert island_generators(c, parts) == [[1, 2, 3, 6, 7, 8, 9, 10], [4, 5]]


def test_paper_trip_and_intact_network_stay_connected():
    c = load_case()
    assert islands(c) == [list(range(1, 40))]
    assert islands(c, [[16, 17]]) == [list(range(1, 40))]
    assert islands(c, [(17, 16)]) == [list(range(1, 40))]      # either direction names the line


def test_load_only_island_and_single_machine():
    c = load_case()
    parts = islands(c, [[11, 12], [12, 13]])                   # bus 12 hangs on two transformers
    assert [12] in parts and len(parts) == 2
    assert island_generators(c, parts) == [list(range(1, 11)), []]
    parts = islands(c, [[2, 30]])                              # step-up transformer of the machine at bus 30 (generator 1)
    assert parts[1] == [30] and island_generators(c, parts)[1] == [1]
