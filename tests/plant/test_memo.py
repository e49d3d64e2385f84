"""The plants' per-parameters constant tables: the last answer kept by the parameters' identity."""

from dataclasses import dataclass

from console.plant._memo import last_by_identity


@dataclass(frozen=True)
class _Params:
    k: float


def test_the_last_answer_is_reused_for_the_same_object_and_key_only():
    calls = []

    def build(params, n):
        calls.append((params, n))
        return (params.k,) * n

    lookup = last_by_identity(build)
    p = _Params(2.0)
    assert lookup(p, 3) == (2.0, 2.0, 2.0)
    assert lookup(p, 3) == (2.0, 2.0, 2.0) and len(calls) == 1  # same object, same key: no rebuild
    assert lookup(p, 2) == (2.0, 2.0) and len(calls) == 2  # another key
    assert lookup(_Params(2.0), 2) == (2.0, 2.0) and len(calls) == 3  # an equal but other object


def test_parameters_without_a_float_form_give_an_empty_table_and_keep_the_last_answer():
    def build(params, n):
        if params is None:
            raise TypeError("array-valued")
        return (params.k,) * n

    lookup = last_by_identity(build)
    p = _Params(1.0)
    assert lookup(p, 1) == (1.0,)
    assert lookup(None, 1) == ()
    assert lookup(p, 1) == (1.0,)
