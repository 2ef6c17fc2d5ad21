"""Methods are found by name: the installed entry points (`reconbench.methods`) and, for a
test or a program that embeds reconbench, those registered in-process (`register_method`,
`registered_methods`)."""
import pytest

from methods.base import Method, Reconstruction, available_methods, load_method, register_method, registered_methods


class Echo(Method):
    """Returns an empty reconstruction labelled with its variant."""

    name = "echo"
    description = "test method"
    variant_names = ("loud",)

    def reconstruct(self, scene, progress=False):
        return Reconstruction(label=self.display_name)


class OtherOracle(Echo):
    name = "gt-tsdf"


def test_a_registered_method_loads_by_name_with_its_variant_beside_the_installed_ones():
    installed = set(available_methods())
    assert "gt-tsdf" in installed and "echo" not in installed
    with registered_methods({"echo": Echo}):
        assert set(available_methods()) == installed | {"echo"}
        method = load_method("echo:loud", device="cpu")
        assert isinstance(method, Echo) and method.reconstruct(None).label == "echo:loud"
    assert set(available_methods()) == installed  # the block undid itself
    with pytest.raises(KeyError, match="unknown method 'echo'"):
        load_method("echo")


def test_a_registered_method_hides_an_installed_one_of_its_name_and_only_hides_every_other():
    installed = set(available_methods())
    with registered_methods({"gt-tsdf": OtherOracle}):
        assert type(load_method("gt-tsdf")) is OtherOracle
        with registered_methods({"echo": Echo}, only=True):
            assert set(available_methods()) == {"echo"}
            with pytest.raises(KeyError, match="registered methods: echo\"$"):
                load_method("gt-tsdf")
        assert type(load_method("gt-tsdf")) is OtherOracle  # the outer block's registry is back
    assert type(load_method("gt-tsdf")) is not OtherOracle and set(available_methods()) == installed


def test_register_method_lasts_for_the_process_until_a_block_ends_that_began_before_it():
    with registered_methods({}):  # this test's registration must not outlive it
        register_method("echo", Echo)
        assert available_methods()["echo"] is Echo
    assert "echo" not in available_methods()


@pytest.mark.parametrize("name, cls, error, match", [
    ("echo:loud", Echo, ValueError, "without ':'"),
    ("", Echo, ValueError, "non-empty"),
    ("echo", object, TypeError, "not a subclass of methods.base.Method"),
])
def test_a_bad_registration_is_a_one_line_error(name, cls, error, match):
    with pytest.raises(error, match=match):
        register_method(name, cls)
    with pytest.raises(error, match=match):
        with registered_methods({name: cls}):
            pass
    assert name not in available_methods()
