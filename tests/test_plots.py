import matplotlib.pyplot as plt
import pytest

from critique.plots import save_figure


def test_save_figure_is_deterministic_and_atomic(tmp_path):
    def draw():
        fig, ax = plt.subplots()
        ax.plot([0, 1, 2], [1, 0, 1])
        return fig

    a = save_figure(draw(), "curve", tmp_path / "a")
    b = save_figure(draw(), "curve", tmp_path / "b")
    assert [p.name for p in a] == ["curve.png", "curve.svg"]
    assert all(x.read_bytes() == y.read_bytes() for x, y in zip(a, b, strict=True))
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["curve.png", "curve.svg"]
    plt.close("all")


@pytest.mark.parametrize("name", ["", "../x", "a b", "fig.png"])
def test_save_figure_rejects_bad_names(tmp_path, name):
    with pytest.raises(ValueError, match="plain file stem"):
        save_figure(plt.figure(), name, tmp_path)
    plt.close("all")
