import pfmap_jax as pf


def test_public_names_exist_and_sorted():
    assert pf.__all__ == sorted(pf.__all__)
    for name in pf.__all__:
        assert hasattr(pf, name), name
    assert {"cvm", "linear"} <= set(pf.available_methods())
