"""FP2 backend plugin for ExampleVla."""

from fp2.lazy import lazy_exports

# Resolved on first use, so that `fp2 --help` (which reads every plugin) never imports torch.
__getattr__, __dir__ = lazy_exports(
    __name__,
    {"ExampleVlaBackend": "fp2_example_vla.backend", "ExampleVlaConfig": "fp2_example_vla.model"},
)

__all__ = ["ExampleVlaBackend", "ExampleVlaConfig"]
