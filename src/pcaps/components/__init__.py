"""The physics of a problem as components (:class:`~pcaps.components.base.Component`).

:data:`BUILTIN` maps each ``scene.physics`` name to its component; :func:`for_scene`
returns the components of a scene (and any a script adds), in attach order, or raises
SceneError naming what is missing.  A new physics is a new module here, its scene keys
(:mod:`pcaps.scene`) and its tests; the problem and the runner do not change.

=================  ===========================  =========================================
physics            needs                        provides
=================  ===========================  =========================================
``acoustics``      --                           the acoustic field (3.1)-(3.3)
``streaming``      the acoustic field           the acoustic stress (2.11): the fixed-
                                                capsule streaming, or the load on a
                                                membrane
``membrane``       the mesh motion (and, with   the membrane (3.6) and its flow: the
                   an acoustic field, the       state of a time-dependent problem
                   acoustic stress)
``mesh_motion``    the membrane                 the mesh motion
=================  ===========================  =========================================

Implied by the scene's values (:data:`IMPLIED`): ``imposed_shear``
(``flow.shear_rate_1_s`` != 0; needs the membrane, moves the walls of its flow).
"""

from __future__ import annotations

from collections.abc import Sequence

from pcaps.components.acoustics import Acoustics
from pcaps.components.base import Component, missing, ordered
from pcaps.components.imposed_shear import ImposedShear
from pcaps.components.membrane import Membrane
from pcaps.components.mesh_motion import MeshMotionComponent
from pcaps.components.streaming import Streaming

__all__ = ["BUILTIN", "IMPLIED", "Component", "for_scene"]

#: the component of each ``scene.physics`` name
BUILTIN: dict[str, type[Component]] = {c.name: c for c in (Acoustics, Streaming, Membrane,
                                                           MeshMotionComponent)}
#: the components a scene implies by its values (``implied(scene)``), not by its list
IMPLIED: tuple[type[Component], ...] = (ImposedShear,)


def for_scene(scene, extra: Sequence[Component] = ()) -> list[Component]:
    """Return the components of ``scene.physics`` and ``extra``, in attach order.

    Raises SceneError naming each piece a component needs and none provides, and what the
    components find wrong with the scene (:meth:`Component.check`) -- before anything is
    built or written.  Not collective.
    """
    from pcaps.scene import SceneError

    if not scene.physics:
        raise SceneError([f"scene.physics is empty: list the physics to solve (of "
                          f"{', '.join(BUILTIN)})"])
    unknown = [name for name in scene.physics if name not in BUILTIN]
    if unknown:
        raise SceneError([f"scene.physics: no component for {name!r} (known: "
                          f"{', '.join(BUILTIN)})" for name in unknown])
    components = ordered([BUILTIN[name]() for name in scene.physics]
                         + [c() for c in IMPLIED if c.implied(scene)] + list(extra))
    errors = [f"scene.physics = {list(scene.physics)}: {text}" for text in missing(components)]
    if not errors:
        errors = [text for c in components for text in c.check(scene)]
    if errors:
        raise SceneError(errors)
    return components
