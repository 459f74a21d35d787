"""PettingZoo's own test suite (examples/clients/pettingzoo_api.py) at N = 1 and 3, every configuration."""

from clientlib import load_example

ex = load_example("pettingzoo_api")


def test_pettingzoo_suite():
    results = ex.main(segments=(1, 3), cycles=20)
    for n in (1, 3):
        assert set(ex.CONFIGS) == {"coordinator", "segments_only", "segments_only_ik"}
        for name in ex.CONFIGS:
            assert results[(n, name)] == ["parallel_api_test", "api_test", "parallel_seed_test", "seed_test",
                                          "state_test", "render_test"]
    assert results["max_cycles_test"]
