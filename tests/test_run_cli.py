import pytest

from bench.commands.run import parse_checkpoints


def test_a_bare_checkpoint_belongs_to_the_one_named_method():
    assert parse_checkpoints("a.pt", ["volumefusion"]) == {"volumefusion": "a.pt"}
    with pytest.raises(ValueError, match="one method"):
        parse_checkpoints("a.pt", ["volumefusion", "atlas"])
    with pytest.raises(ValueError, match="one method"):
        parse_checkpoints("a.pt", None)


def test_checkpoints_by_method_name_cover_several_methods():
    got = parse_checkpoints("volumefusion=a.pt, atlas=b.pt", ["volumefusion", "atlas", "gt-tsdf"])
    assert got == {"volumefusion": "a.pt", "atlas": "b.pt"}
    with pytest.raises(ValueError, match="does not run"):
        parse_checkpoints("colmap=c.pt", ["volumefusion"])
    with pytest.raises(ValueError, match="NAME=PATH"):
        parse_checkpoints("volumefusion=", ["volumefusion"])
