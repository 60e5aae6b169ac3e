import numpy as np
import pytest

from bonegraph.hashing import canonical, digest


def test_types_are_distinguished():
    values = [1, 1.0, "1", True, [1], {"a": 1}, None]
    assert len({digest(v) for v in values}) == len(values)


def test_arrays_hash_dtype_shape_and_bytes():
    a = np.zeros(4, dtype=np.float32)
    assert digest(a) != digest(np.zeros(4, dtype=np.float64))
    assert digest(a) != digest(a.reshape(2, 2))
    assert digest(a) == digest(np.zeros(4, dtype=np.float32))


def test_dict_order_does_not_matter():
    assert digest({"a": 1, "b": 2}) == digest({"b": 2, "a": 1})


def test_nan_rejected_with_path():
    with pytest.raises(ValueError, match=r"\$\.params\.x"):
        canonical({"params": {"x": float("nan")}})


def test_unhashable_value_names_its_field():
    with pytest.raises(TypeError, match=r"\$\.p\[1\]"):
        canonical({"p": [1, object()]})
