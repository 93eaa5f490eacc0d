"""The simulated workcell: the Panda, its tools and the fixtures, assembled in code with MjSpec.

Contact and material choices are documented in one place: ``models/CONTACT.md``.
"""

from models.workcell import SceneConfig, build_workcell

__all__ = ["SceneConfig", "build_workcell"]
