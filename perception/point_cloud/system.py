"""PerceptionSystem: the robot camera's RGB-D frame to the objects and obstacles on the table,
as a Drake LeafSystem.

Input ports: "color_image" (ImageRgba8U) and "depth_image" (ImageDepth32F).
Output ports: "point_cloud" (a Drake PointCloud, world frame, with colours), "objects" (the
EstimatedObject of every cluster), "object_to_pick" (the EstimatedObject that matches the
description, or None), "obstacles" (ObstacleBox list: the height map of all but the object to
pick), "failure" ("" when an object was found, else "reason: detail") and "scene_estimate" (all
of it, as a SceneEstimate).
The description of the object to pick is a parameter, in the Context (`set_description`); the
estimate is computed once per frame and cached, when a port is evaluated.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.perception import BaseField, Fields, PointCloud as DrakePointCloud
from pydrake.systems.framework import LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from perception.objects import ObjectDescription
from perception.point_cloud.scene_estimate import SceneEstimate, estimate_scene


class PerceptionSystem(LeafSystem):
    def __init__(
        self, K: np.ndarray, X_WC: np.ndarray, description: ObjectDescription,
        depth_range: tuple[float, float] = (0.0, np.inf), table_extent=None,
        robot_mask: Callable[[np.ndarray], np.ndarray] | None = None,
    ):
        super().__init__()
        self._K, self._X_WC = np.asarray(K, dtype=float), np.asarray(X_WC, dtype=float)
        self._depth_range, self._table_extent, self._robot_mask = depth_range, table_extent, robot_mask
        self._description = self.DeclareAbstractParameter(AbstractValue.Make(description))
        self._color = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self._estimate = self.DeclareCacheEntry(
            "scene_estimate",
            ValueProducer(allocate=AbstractValue.Make(object()).Clone, calc=self._calc_estimate),
            {self.input_port_ticket(self._color.get_index()), self.input_port_ticket(self._depth.get_index()),
             self.all_parameters_ticket()},
        )
        self.DeclareAbstractOutputPort("scene_estimate", lambda: AbstractValue.Make(object()),
                                       lambda context, output: output.set_value(self.estimate(context)))
        self.DeclareAbstractOutputPort("point_cloud", lambda: Value(DrakePointCloud()), self._calc_cloud)
        self.DeclareAbstractOutputPort("objects", lambda: AbstractValue.Make([]),
                                       lambda context, output: output.set_value(list(self.estimate(context).objects)))
        self.DeclareAbstractOutputPort("object_to_pick", lambda: AbstractValue.Make(object()),
                                       lambda context, output: output.set_value(self.estimate(context).object_to_pick))
        self.DeclareAbstractOutputPort("obstacles", lambda: AbstractValue.Make([]),
                                       lambda context, output: output.set_value(list(self.estimate(context).obstacles)))
        self.DeclareAbstractOutputPort("failure", lambda: Value(""), self._calc_failure)

    def set_description(self, context, description: ObjectDescription) -> None:
        context.get_mutable_abstract_parameter(self._description).set_value(description)

    def estimate(self, context) -> SceneEstimate:
        return self._estimate.Eval(context)

    def _calc_estimate(self, context, value) -> None:
        rgba = np.array(self._color.Eval(context).data)
        depth = np.array(self._depth.Eval(context).data)[:, :, 0]
        description = context.get_abstract_parameter(self._description).get_value()
        value.set_value(estimate_scene(
            depth, rgba[:, :, :3], self._K, self._X_WC, description, self._depth_range,
            self._table_extent, robot_mask=self._robot_mask,
        ))

    def _calc_cloud(self, context, output) -> None:
        cloud = self.estimate(context).cloud
        drake_cloud = DrakePointCloud(len(cloud), Fields(BaseField.kXYZs | BaseField.kRGBs))
        drake_cloud.mutable_xyzs()[:] = cloud.p_W.T
        drake_cloud.mutable_rgbs()[:] = cloud.rgb.T
        output.set_value(drake_cloud)

    def _calc_failure(self, context, output) -> None:
        failure = self.estimate(context).failure
        output.set_value("" if failure is None else f"{failure[0]}: {failure[1]}")
