"""cosmo for Python: VLN evaluation, environment, tokenizer and agent, in Rust.

The rendering-free ``MatterSim`` drop-in ships in the same distribution
(``import MatterSim``).
"""

from cosmo._native import (
    Agent,
    DataError,
    Env,
    NotFoundError,
    Tokenizer,
    __version__,
    score,
    synth,
)

__all__ = [
    "Agent",
    "DataError",
    "Env",
    "NotFoundError",
    "Tokenizer",
    "__version__",
    "score",
    "synth",
]
