"""Several trained networks of one input kind, searched as one: their response maps are averaged
(and their scale heads' maps, when every member has one).

The members share the embedding (representation, bins, input normalisation) and the crop
sizes, so one embedded template and one set of search crops serve them all; each member
runs its own backbone and head. :class:`EnsembleBranches` speaks the branches protocol of
:class:`~siamevent.tracking.siamese_core.SiameseLocator`.
"""

from __future__ import annotations

import numpy as np

from siamevent.errors import TrackingError
from siamevent.tracking.siamese_core import TorchBranches

#: ModelConfig fields the members must agree on, so that they read the same crops
SHARED_FIELDS = ("representation", "bins", "input_norm", "exemplar_size", "instance_size", "template_input")


class MemberTemplates(list):
    """The members' template features, one per member. Scaled and added member by member, so the
    locator's template update (``(1 - rate) z + rate z_new``) blends each member's own template."""

    def __mul__(self, weight: float) -> "MemberTemplates":
        return MemberTemplates(features * weight for features in self)

    __rmul__ = __mul__

    def __add__(self, other) -> "MemberTemplates":
        return MemberTemplates(a + b for a, b in zip(self, other, strict=True))


class EnsembleBranches:
    """``template(z)`` per member; ``responses`` = the members' response maps, averaged."""

    def __init__(self, nets, model_configs):
        if len(nets) < 2:
            raise TrackingError("an ensemble needs at least two networks")
        first = model_configs[0]
        for k, config in enumerate(model_configs[1:], start=1):
            differing = [f for f in SHARED_FIELDS if getattr(config, f) != getattr(first, f)]
            if differing:
                raise TrackingError(
                    f"ensemble member {k} differs from member 0 in {', '.join(differing)}; "
                    "members must read the same crops"
                )
        self.members = [TorchBranches(net) for net in nets]
        # a mixed ensemble has no head: the box size of those without one would be a guess
        self.has_scale_head = all(member.has_scale_head for member in self.members)

    def template(self, z: np.ndarray):
        return MemberTemplates(member.template(z) for member in self.members)

    def responses(self, templates, x: np.ndarray) -> np.ndarray:
        maps = [member.responses(zf, x) for member, zf in zip(self.members, templates)]
        return np.mean(maps, axis=0, dtype=np.float32)

    def responses_and_scales(self, templates, x: np.ndarray):
        """The averaged responses and, when every member has a scale head, their averaged scale maps."""
        runs = [member.responses_and_scales(zf, x) for member, zf in zip(self.members, templates)]
        return self._averaged(runs, self.has_scale_head)

    def responses_scales_and_features(self, templates, x: np.ndarray, with_scales: bool):
        """As :meth:`responses_and_scales` (scale maps only ``with_scales``), and the members' search
        features side by side along the channels, for the online filter."""
        with_scales = with_scales and self.has_scale_head
        runs = [member.responses_scales_and_features(zf, x, with_scales) for member, zf in zip(self.members, templates)]
        return (*self._averaged(runs, with_scales), np.concatenate([run[2] for run in runs], axis=1))

    @staticmethod
    def _averaged(runs, with_scales: bool):
        responses = np.mean([run[0] for run in runs], axis=0, dtype=np.float32)
        return responses, (np.mean([run[1] for run in runs], axis=0, dtype=np.float32) if with_scales else None)
