"""A learner's thread count stays its own: the caller's count is back after it returns or raises."""

import ast
from pathlib import Path

import pytest
import torch

import fisher_rl
from fisher_rl.utils.threads import restores_torch_threads

SRC = Path(fisher_rl.__file__).parent


@restores_torch_threads
def _work(n, fail=False):
    torch.set_num_threads(n)
    if fail:
        raise RuntimeError("diverged")
    return torch.get_num_threads()


def test_the_callers_thread_count_is_back_after_a_return_and_after_a_raise():
    before = torch.get_num_threads()
    other = 2 if before != 2 else 3
    try:
        assert _work(other) == other  # set for the function's own work
        assert torch.get_num_threads() == before
        with pytest.raises(RuntimeError, match="diverged"):
            _work(other, fail=True)
        assert torch.get_num_threads() == before
    finally:
        torch.set_num_threads(before)
    assert _work.__name__ == "_work"  # functools.wraps: stage registration compares names


def test_every_function_that_sets_the_thread_count_gives_it_back():
    """No function in the package calls ``torch.set_num_threads`` without the decorator."""
    unscoped = []
    for path in SRC.rglob("*.py"):
        if path.name == "threads.py" and path.parent.name == "utils":
            continue
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            sets = any(
                isinstance(n, ast.Call)
                and isinstance(n.func, ast.Attribute)
                and n.func.attr == "set_num_threads"
                for n in ast.walk(fn)
            )
            decorated = any(
                (d.id if isinstance(d, ast.Name) else getattr(d, "attr", None))
                == "restores_torch_threads"
                for d in fn.decorator_list
            )
            if sets and not decorated:
                unscoped.append(f"{path.relative_to(SRC)}:{fn.name}")
    assert not unscoped, unscoped
    modules = [
        p
        for p in SRC.rglob("*.py")
        if "set_num_threads" in p.read_text() and p.name != "threads.py"
    ]
    # the one training stage and the trainer
    assert {p.name for p in modules} >= {"training.py", "trainer.py"}
