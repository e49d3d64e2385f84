"""The one error type of the vision package."""


class ReconstructionError(ValueError):
    """Input that cannot give a trustworthy surface (unreadable or mismatched images, no texture, no parallax,
    motion along the optical axis, too few matches). The message says what is wrong and what would help."""
