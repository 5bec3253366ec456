"""The Planner panel's waypoint edits (a mixin of ui/panels/planner_panel.PlannerPanel).

Each edit of the stored mission (a position, depth, heading or dwell typed in the
table, a move up / down or a drag in the visiting order, an insert at a leg's middle,
a delete, a station added by picking on the mesh) goes through core/planning/plan_edit.py,
is checked against the plan's clearance (a station in the clearance, inside the hull
or above the water is refused with one sentence; a new straight leg that passes too
close stays unchecked until Re-plan legs or Re-solve tour) and replaces the plan's
meta as one undoable edit (results.replace_plan). What a station placed, moved or
turned by hand sees is worked out with the plan's sonar model (meta "hand_seen").
One selection serves the table, the 3-D view and the Tour map: ``select_station``.
"""

from __future__ import annotations


from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document import results
from hullplanner_app.core.document.results import site_of
from hullplanner_app.core.planning.plan_edit import edited_plan_meta, stored_hand_seen, unchecked_pairs
from hullplanner_app.core.survey.site import Site


class WaypointEdits:
    """The edits and the selection of the Planner's stations; the panel provides
    ``project``, ``window``, ``table``, ``tour_map``, ``mission()``, ``_meta()`` and ``draw()``."""

    def _record(self, meta: dict, label: str) -> None:
        edit = results.replace_plan(self.project, meta, label)
        if edit is None:
            self.window.statusBar().showMessage(f"{label}: nothing changed.", 4000)
            return
        self.window.statusBar().showMessage(label, 5000)
        self.window.after_edit()

    def _edited(self, mission, pairs: set, label: str, note: str = "") -> None:
        meta = self._meta()
        self.last_refusal = None
        self._record(edited_plan_meta(meta, mission, pairs, self._hand_seen_of(mission, meta)), label)
        if note:
            self.window.statusBar().showMessage(f"{label}: {note}", 8000)

    def _unchecked(self, mission, new_legs) -> set:
        """Unchecked legs as (view, view) pairs, which stay true through later
        edits: this edit's new straight legs, and the earlier ones still flown."""
        return unchecked_pairs(mission, new_legs, (self._meta() or {}).get("unchecked_legs", []))

    def _checker(self):
        """The plan's clearance check (core/planning/plan_edit.py edit_checker), kept while
        the mesh and the plan's settings stay; None without a mesh (edits stay unchecked)."""
        from hullplanner_app.core.planning.plan_edit import edit_checker

        mesh, meta = self._mesh(), self._meta()
        if mesh is None or meta is None or not meta.get("settings"):
            return None
        key = (id(mesh), repr(sorted(meta["settings"].items())))
        cached = getattr(self, "_checker_cache", None)
        if cached is None or cached[0] != key:
            try:
                cached = (key, edit_checker(mesh, meta["settings"]))
            except InputError:
                cached = (key, None)
            self._checker_cache = cached
        return cached[1]

    def _engine(self):
        """The plan's sonar model on the final mesh (plan_edit.visibility_engine), kept like the checker."""
        from hullplanner_app.core.planning.plan_edit import visibility_engine

        mesh, meta = self._mesh(), self._meta()
        if mesh is None or meta is None or not meta.get("settings"):
            return None
        key = (id(mesh), repr(sorted(meta["settings"].items())))
        cached = getattr(self, "_engine_cache", None)
        if cached is None or cached[0] != key:
            try:
                cached = (key, visibility_engine(mesh, meta["settings"]))
            except InputError:
                cached = (key, None)
            self._engine_cache = cached
        return cached[1]

    def _hand_seen_of(self, mission, meta: dict):
        """What the stations placed, moved or turned by hand in ``mission`` see (the stored
        record, completed through the sonar model); None when there is no model to see with."""
        from hullplanner_app.core.planning.plan_edit import hand_seen_faces

        engine, planned = self._engine(), self._planned_views()
        if engine is None or not planned:
            return None
        return hand_seen_faces(engine, mission, planned, stored_hand_seen(meta))

    def _planned_views(self) -> int:
        """How many views the plan's seen-face arrays cover (new views are numbered past them)."""
        indptr = results.plan_arrays(self.project).get("seen_indptr")
        return 0 if indptr is None else max(len(indptr) - 1, 0)

    def _can_edit(self) -> bool:
        if self.running:
            self.window.statusBar().showMessage("Wait for the planning worker to finish before editing.", 4000)
            return False
        return True

    def _legs_note(self, mission, blocked) -> str:
        """What the edit's new legs came to, in one sentence."""
        if not blocked:
            return "its legs keep the clearance."
        n = len(mission.stations)
        names = ", ".join(f"{k + 1} → {(k + 1) % n + 1}" for k in blocked)
        return f"the leg{'s' if len(blocked) > 1 else ''} {names} pass{'' if len(blocked) > 1 else 'es'} closer " \
               f"than the clearance: re-plan the legs (the order kept) or re-solve the tour."

    def _refuse(self, exc: InputError) -> None:
        """An edit that cannot be made: one sentence in the status line, the table as it was."""
        self.window.statusBar().showMessage(str(exc), 10000)
        self.last_refusal = str(exc)
        self._fill_table(self.mission())

    def edit_station(self, row: int, field: str, value: float) -> None:
        """The operator typed ``value`` into ``field`` of station ``row`` (waypoint_table.py
        FIELDS, in the units the table shows): one undoable edit, checked against the
        clearance; an impossible position is refused in the status line."""
        from hullplanner_app.core.planning.plan_edit import set_station, typed_change

        if not self._can_edit():
            self._fill_table(self.mission())
            return
        mission = self.mission()
        if mission is None or not 0 <= row < len(mission.stations):
            return
        try:
            site = site_of(self.project)
        except InputError:
            site = Site()
        keyword = {"x": "x", "y": "y", "depth": "depth", "heading": "heading_deg", "dwell": "dwell_s"}.get(field)
        if keyword is None:
            return
        change = typed_change(mission.stations[row], site, **{keyword: value})
        what = {"x": "moved", "y": "moved", "depth": "moved", "heading": "turned", "dwell": "hover time set"}[field]
        try:
            edited, blocked = set_station(mission, row, checker=self._checker(), planned_views=self._planned_views(),
                                          **change)
        except InputError as exc:
            self._refuse(exc)
            return
        label = f"Station {row + 1} {what}" + (f" to {value:g} s" if field == "dwell" else "")
        self._edited(edited, self._unchecked(edited, blocked), label,
                     self._legs_note(edited, blocked) if "position_m" in change else "")
        self.select_station(row)

    def move_selected(self, step: int) -> None:
        """The selected station one place earlier (``step`` -1) or later (+1) in the tour."""
        if not self._can_edit():
            return
        mission, rows = self.mission(), sorted(self.table.selected_rows())
        if mission is None or len(rows) != 1:
            self.window.statusBar().showMessage("Select one station to move in the visiting order.", 4000)
            return
        row, target = rows[0], rows[0] + step
        if not 0 <= target < len(mission.stations):
            self.window.statusBar().showMessage(f"Station {row + 1} is already "
                                                f"{'first' if step < 0 else 'last'}.", 4000)
            return
        self.move_station(row, target)

    def move_station(self, row: int, target: int) -> None:
        """Station ``row`` visited at place ``target`` (both 0 first): one undoable edit, its
        new legs checked against the clearance; the station stays selected."""
        from hullplanner_app.core.planning.plan_edit import move_in_order

        mission = self.mission()
        if not self._can_edit() or mission is None or row == target:
            return
        try:
            edited, blocked = move_in_order(mission, row, target, checker=self._checker())
        except InputError as exc:
            self._refuse(exc)
            return
        self._edited(edited, self._unchecked(edited, blocked), f"Station {row + 1} moved to place {target + 1}",
                     self._legs_note(edited, blocked))
        self.select_station(target)

    def insert_selected(self) -> None:
        """A new station half-way along the leg after the selected one."""
        from hullplanner_app.core.planning.plan_edit import insert_after

        if not self._can_edit():
            return
        mission, rows = self.mission(), sorted(self.table.selected_rows())
        if mission is None or len(rows) != 1:
            self.window.statusBar().showMessage("Select the station after which to insert one.", 4000)
            return
        try:
            edited, index, blocked = insert_after(mission, rows[0], checker=self._checker(),
                                                  planned_views=self._planned_views())
        except InputError as exc:
            self._refuse(exc)
            return
        self._edited(edited, self._unchecked(edited, blocked), f"Inserted station {index + 1}",
                     self._legs_note(edited, blocked))
        self.select_station(index)

    def delete_selected(self) -> None:
        from hullplanner_app.core.planning.plan_edit import delete_station

        if not self._can_edit():
            return
        mission = self.mission()
        rows = sorted(self.table.selected_rows(), reverse=True)
        if mission is None or not rows:
            self.window.statusBar().showMessage("Select the stations to delete in the table.", 4000)
            return
        pairs = {tuple(p) for p in self._meta().get("unchecked_legs", [])}
        checker = self._checker()
        try:
            for row in rows:  # from the last, so the earlier indices stay valid
                mission, legs = delete_station(mission, row, checker=checker)
                pairs = unchecked_pairs(mission, legs, pairs)
        except InputError as exc:
            self.window.show_error(str(exc))
            return
        names = ", ".join(str(r + 1) for r in sorted(rows))
        self.table.clearSelection()
        self._edited(mission, pairs, f"Deleted station{'s' if len(rows) > 1 else ''} {names}")

    def add_station_at(self, point_m, normal) -> None:
        """A new station looking at the hull point ``point_m`` whose face normal is
        ``normal``: after the one selected station, else where the tour grows least."""
        from hullplanner_app.core.planning.plan_edit import add_station, insert_after, station_from_pick

        mission = self.mission()
        if mission is None:
            self.window.show_error("Plan a mission first.")
            return
        rows = sorted(self.table.selected_rows())
        try:
            position, heading = station_from_pick(point_m, normal, float(self._meta()["settings"]["clearance_m"]))
            if len(rows) == 1:
                mission, index, unchecked = insert_after(mission, rows[0], position, heading, self._checker(),
                                                         self._planned_views())
            else:
                mission, index, unchecked = add_station(mission, position, heading, checker=self._checker(),
                                                        planned_views=self._planned_views())
        except InputError as exc:
            self._refuse(exc)
            return
        self._edited(mission, self._unchecked(mission, unchecked), f"Added station {index + 1}",
                     self._legs_note(mission, unchecked))
        self.select_station(index)

    # -- one selection for the table, the 3-D view and the map ---------------------------
    def select_station(self, index: int) -> None:
        """Select station ``index`` (visiting order, 0 first) alone and scroll the table to
        it; the view and the map ring it (a click on a station in either comes here)."""
        if not 0 <= index < self.table.rowCount():
            return
        self.table.select_rows({index}, index)
        self.table.scrollToItem(self.table.item(index, 0))

    def selected_stations(self) -> list[int]:
        return sorted(self.table.selected_rows())

    def _selection_changed(self) -> None:
        from hullplanner_app.ui.view.plan_layers import draw_selection

        rows = self.table.selected_rows()
        if self.show_seen.isChecked():
            self.draw()  # the seen faces follow the selection too
        else:
            try:
                mission = self.mission()
            except InputError:
                mission = None
            draw_selection(self.window.viewport, mission, rows)
        self.tour_map.set_selection(rows)
