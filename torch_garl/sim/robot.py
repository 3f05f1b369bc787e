"""B synchro-drive robots in one pymunk space: each sees only the walls, never another robot.

Putting all robots in one space (robots share a non-colliding shape group) is the same as B copies
of the world, at the cost of one ``space.step`` per sub-step. The drive sets each body's velocity
in its velocity callback, so pymunk's contact solver still acts on the commanded velocity and a
robot pushed against a wall stops at it instead of passing through. The callback is a bare cffi
callback on pymunk's own ``cpBodySetVelocity`` where pymunk exposes its cffi module (its public
``velocity_func`` otherwise: the same physics, at about three times the cost per call).
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pb

from .world import World

try:  # pymunk's cffi module: the drive callback then runs without pymunk's Python wrapper per call
    from pymunk._chipmunk_cffi import ffi as _ffi, lib as _lib
except ImportError:  # pragma: no cover - another pymunk 7 build: the public velocity_func
    _ffi = _lib = None

__all__ = ["RobotBodies", "WALL_CATEGORY", "ROBOT_CATEGORY"]

WALL_CATEGORY = 0b01
ROBOT_CATEGORY = 0b10


class RobotBodies:
    """The pymunk side of the simulator: walls as static segments, B circular robot bodies.

    Poses are [B, 3] (x, y, heading). The heading is integrated here exactly (synchro-drive: the
    steering turns at the commanded rate whatever the body touches); pymunk moves the bodies.
    A robot touches a wall during a sub-step when one of its contacts is open after it: ``begin``
    and ``separate`` handlers count each robot's open contacts (the contacts pymunk's ``pre_solve``
    would be called for, without a Python call per contact and sub-step).
    """

    def __init__(self, world: World, batch: int, radius: float, collision_slop: float = 1e-4):
        self.batch = batch
        self.radius = radius
        space = pymunk.Space()
        space.collision_slop = collision_slop
        space.iterations = 10
        wall_filter = pymunk.ShapeFilter(categories=WALL_CATEGORY)
        for x1, y1, x2, y2 in world.segments:
            seg = pymunk.Segment(space.static_body, (float(x1), float(y1)), (float(x2), float(y2)), 0.0)
            seg.filter = wall_filter
            seg.friction = 0.0
            seg.elasticity = 0.0
            seg.collision_type = _WALL_TYPE
            space.add(seg)
        self._robot_filter = pymunk.ShapeFilter(group=1, categories=ROBOT_CATEGORY, mask=WALL_CATEGORY)
        self._command: list[tuple[float, float]] = [(0.0, 0.0)] * batch
        self._fast_drive = _ffi is not None and hasattr(pymunk.Body(1.0, math.inf), "_body")
        # one C callback per robot, reused by each new body of that robot (kept alive here)
        self._drive_callbacks = [_ffi.callback("cpBodyVelocityFunc", self._velocity_func_c(i)) for i in range(batch)] \
            if self._fast_drive else []
        self._open_contacts = np.zeros(batch, dtype=np.int64)
        self.space = space
        self.bodies: list[pymunk.Body] = []
        self.shapes: list[pymunk.Circle] = []
        for i in range(batch):
            body, shape = self._new_robot(i)
            self.bodies.append(body)
            self.shapes.append(shape)
        self.wall_filter = pymunk.ShapeFilter(mask=WALL_CATEGORY)
        self._contact = np.zeros(batch, dtype=bool)
        space.on_collision(_ROBOT_TYPE, _WALL_TYPE, begin=self._begin, separate=self._separate)
        self.heading = np.zeros(batch)
        self.parked = np.zeros(batch, dtype=bool)  # robots taken out of the space (:meth:`park`)
        self._parked_vectors = {"position": np.zeros((batch, 2)), "velocity": np.zeros((batch, 2))}  # rows as parked
        self._rows_changed()
        self._buffer = pb.Buffer()
        self._index = {body.id: i for i, body in enumerate(self.bodies)}  # body id -> robot index, kept as bodies change
        self._ids = np.array([body.id for body in self.bodies], dtype=np.uintp)  # [B] each robot's body id
        self._reindex()

    def _new_robot(self, i: int) -> tuple[pymunk.Body, pymunk.Circle]:
        body = pymunk.Body(1.0, math.inf)
        if self._fast_drive:
            _lib.cpBodySetVelocityUpdateFunc(body._body, self._drive_callbacks[i])
        else:
            body.velocity_func = self._velocity_func(i)
        shape = pymunk.Circle(body, self.radius)
        shape.filter = self._robot_filter
        shape.friction = 0.0
        shape.elasticity = 0.0
        shape.collision_type = _ROBOT_TYPE
        self.space.add(body, shape)
        return body, shape

    def _reindex(self) -> None:
        """Map pymunk's body records (batch API order, static body included) to robot indices: the
        records :attr:`_rows` that are robots' bodies, in record order, and the robot :attr:`_order` of each."""
        self._buffer.clear()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, self._buffer)
        order = np.frombuffer(self._buffer.int_buf(), dtype=np.uintp)  # [records] body ids
        sorter = np.argsort(self._ids)
        ids = self._ids[sorter]
        at = np.minimum(np.searchsorted(ids, order), len(ids) - 1)
        self._rows = np.flatnonzero(ids[at] == order)
        self._order = sorter[at[self._rows]]  # record row -> robot index
        self._stale = False

    def _velocity_func(self, i: int):
        command = self._command

        def set_velocity(body, gravity, damping, dt):  # pymunk calls this before solving contacts
            body.velocity = command[i]

        return set_velocity

    def _velocity_func_c(self, i: int):
        """The same as :meth:`_velocity_func`, as a cffi callback on the body's C pointer."""
        command, set_velocity = self._command, _lib.cpBodySetVelocity

        def set_velocity_c(body, gravity, damping, dt):
            set_velocity(body, command[i])

        return set_velocity_c

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        self._count_contact(arbiter, 1)

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        self._count_contact(arbiter, -1)

    def _count_contact(self, arbiter: pymunk.Arbiter, change: int) -> None:
        for shape in arbiter.shapes:
            body = shape.body  # None for a shape being removed (its robot's count is reset there)
            i = None if body is None else self._index.get(body.id)
            if i is not None:
                self._open_contacts[i] += change

    def _read_vectors(self, attr: str, field) -> np.ndarray:
        """[B, 2] of a body vector (``attr`` "position" or "velocity", pymunk.batch ``field``), in robot order.
        A parked robot's is the one it was parked with (:meth:`park`: it does not change there)."""
        if self.batch <= _SMALL_BATCH and not self._parked_rows:
            return np.array([tuple(getattr(body, attr)) for body in self.bodies]).reshape(self.batch, 2)
        out = self._parked_vectors[attr].copy()  # (a parked robot's row: as it was parked; the others' are filled here)
        if len(self._going_rows) <= _SMALL_BATCH:  # a few bodies in the space: each read on its own
            for i in self._going_rows:
                out[i] = tuple(getattr(self.bodies[i], attr))
            return out
        if self._stale:
            self._reindex()
        self._buffer.clear()
        pb.get_space_bodies(self.space, field, self._buffer)
        rows = np.frombuffer(self._buffer.float_buf(), dtype=np.float64).reshape(-1, 2)
        out[self._order] = rows[self._rows]
        return out

    def positions(self) -> np.ndarray:
        """[B, 2] body centres."""
        return self._read_vectors("position", pb.BodyFields.POSITION)

    def poses(self) -> np.ndarray:
        """[B, 3] (x, y, heading in radians, wrapped to (-pi, pi])."""
        return np.column_stack([self.positions(), _wrap(self.heading)])

    def place(self, index: np.ndarray, poses: np.ndarray, speed: float = 0.0) -> None:
        """Teleport robots ``index`` [n] to ``poses`` [n, 3], moving at ``speed`` along the heading."""
        for i, (x, y, h) in zip(np.asarray(index).tolist(), np.asarray(poses, dtype=np.float64).tolist()):
            body = self.bodies[i]
            body.position = (x, y)
            velocity = (speed * math.cos(h), speed * math.sin(h))
            body.velocity = velocity
            self._command[i] = velocity
            self._forget_contacts(i)
            self.heading[i] = h

    def _forget_contacts(self, i: int) -> None:
        """A teleported robot gets a new pymunk body: none of the old one's contact history (cached
        arbiters, the solver's bias velocity) may carry over, or a run would depend on where the robot
        was before (and a resumed run would not repeat an uninterrupted one)."""
        old_body, old_shape = self.bodies[i], self.shapes[i]
        if not self.parked[i]:
            self.space.remove(old_body, old_shape)  # (pymunk calls separate for its open contacts)
        else:  # (a parked robot put back into the space with its new body)
            self.parked[i] = False
            self._rows_changed()
        self._open_contacts[i] = 0
        body, shape = self._new_robot(i)
        body.position, body.velocity = old_body.position, old_body.velocity
        self.bodies[i], self.shapes[i] = body, shape
        del self._index[old_body.id]
        self._index[body.id] = i
        self._ids[i] = body.id
        self._stale = True

    def park(self, index: np.ndarray) -> None:
        """Take robots ``index`` [n] out of the space: they stand still and cost nothing in a step until
        :meth:`unpark` puts them back as they were (their contact history gone) or :meth:`place` /
        :meth:`restore` gives them a new body."""
        for i in np.asarray(index, dtype=np.int64).tolist():
            if not self.parked[i]:
                body = self.bodies[i]
                self.space.remove(body, self.shapes[i])
                self._open_contacts[i] = 0
                self.parked[i] = True
                self._parked_vectors["position"][i] = tuple(body.position)
                self._parked_vectors["velocity"][i] = tuple(body.velocity)  # (it stays so: out of the space)
                self._stale = True
        self._rows_changed()

    def unpark(self, index: np.ndarray) -> None:
        """Put parked robots ``index`` [n] back into the space (see :meth:`park`)."""
        for i in np.asarray(index, dtype=np.int64).tolist():
            if self.parked[i]:
                self.space.add(self.bodies[i], self.shapes[i])
                self.parked[i] = False
                self._stale = True
        self._rows_changed()

    def _rows_changed(self) -> None:
        """The robots in the space and those parked, as lists (the per-body loops run over them)."""
        self._going_index = np.flatnonzero(~self.parked)
        self._going_rows = self._going_index.tolist()
        self._parked_rows = np.flatnonzero(self.parked).tolist()

    def snapshot(self) -> dict[str, np.ndarray]:
        """Everything that determines the next steps: positions [B, 2], unwrapped headings [B],
        body velocities [B, 2] and the pending drive commands [B, 2]."""
        return {"xy": self.positions(), "heading": self.heading.copy(), "velocity": self._velocities(),
                "command": np.array(self._command, dtype=np.float64).reshape(self.batch, 2)}

    def restore(self, index: np.ndarray, state: dict[str, np.ndarray]) -> None:
        """Put robots ``index`` [n] into ``state`` (arrays of n rows, as from :meth:`snapshot`)."""
        for k, i in enumerate(np.asarray(index).tolist()):
            body = self.bodies[i]
            body.position = tuple(state["xy"][k].tolist())
            body.velocity = tuple(state["velocity"][k].tolist())
            self._command[i] = tuple(state["command"][k].tolist())
            self._forget_contacts(i)
            self.heading[i] = state["heading"][k]

    def _velocities(self) -> np.ndarray:
        """[B, 2] body velocities."""
        return self._read_vectors("velocity", pb.BodyFields.VELOCITY)

    def _add_velocity(self, delta: np.ndarray) -> None:
        """Add ``delta`` [B, 2] to the current velocity of every body in the space (rows of parked robots unused)."""
        if len(self._going_rows) <= _SMALL_BATCH:  # (a parked robot's velocity stays as it was parked: it is out of the space)
            rows = delta.tolist()
            for i in self._going_rows:
                body, (dx, dy) = self.bodies[i], rows[i]
                vx, vy = body.velocity
                body.velocity = (vx + dx, vy + dy)
            return
        if self._stale:
            self._reindex()
        self._buffer.clear()
        pb.get_space_bodies(self.space, pb.BodyFields.VELOCITY, self._buffer)
        records = np.frombuffer(self._buffer.float_buf(), dtype=np.float64).reshape(-1, 2).copy()
        records[self._rows] += delta[self._order]
        update = pb.Buffer()
        update.set_float_buf(records.ravel())
        pb.set_space_bodies(self.space, pb.BodyFields.VELOCITY, update)

    def drive(self, speed: float, omega: np.ndarray, period: float, substeps: int) -> np.ndarray:
        """Drive every robot at ``speed`` m/s turning at ``omega`` [B] rad/s for ``period`` s.

        Sub-step j moves along the heading at its middle. pymunk integrates positions with the
        velocity left by the previous step's contact solve, so each sub-step's ``velocity_func`` sets
        the *next* sub-step's command, and the first sub-step's command replaces the last one given
        while keeping whatever the solver added. Returns [B] bool: which robots touched a wall.
        """
        dt = period / substeps
        rows = self._going_rows  # (a parked robot is not driven: its command stays as it was parked)
        every = len(rows) == self.batch
        going = slice(None) if every else self._going_index
        heading, turning = self.heading[going], np.asarray(omega)[going]
        mid = heading[None, :] + (np.arange(substeps + 1) + 0.5)[:, None] * (dt * turning)[None, :]  # [n+1, going]
        vx, vy = speed * np.cos(mid), speed * np.sin(mid)
        last = np.array(self._command if every else [self._command[i] for i in rows]).reshape(-1, 2)
        delta = np.column_stack([vx[0], vy[0]]) - last
        if not every:  # (the rows of parked robots unused)
            delta, own = np.zeros((self.batch, 2)), delta
            delta[going] = own
        self._add_velocity(delta)
        vx, vy = vx.tolist(), vy.tolist()
        self._contact[:] = False
        for j in range(substeps):
            if every:
                self._command[:] = zip(vx[j + 1], vy[j + 1])
            else:
                for i, x, y in zip(rows, vx[j + 1], vy[j + 1]):
                    self._command[i] = (x, y)
            self.space.step(dt)
            self._contact |= self._open_contacts > 0
        turn = period * omega
        self.heading = self.heading + (np.where(self.parked, 0.0, turn) if self.parked.any() else turn)
        return self._contact.copy()


_WALL_TYPE, _ROBOT_TYPE = 1, 2
_SMALL_BATCH = 8


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(angle), np.cos(angle))
