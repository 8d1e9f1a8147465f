"""The Gymnasium environment's id, registered without importing Gymnasium (placeholder: the
Gymnasium helper fills this in)."""

ENV_ID = "antmorph/AntBullet-v0"


def register_on_gymnasium_import() -> None:
    """Register ``ENV_ID`` with Gymnasium now if it is imported, else as soon as it is."""
