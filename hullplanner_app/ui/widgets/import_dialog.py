"""File > Import Recording…: a ROS bag into a survey, in a worker process.

The dialog lists the recording's topics with their types, counts and time
spans, pre-selects the sonar and navigation topics by type, and takes the
mount (from /tf_static, or typed in), the time window and the threshold. The
import runs in a worker process (ui/jobs.JobRunner) with progress and
Cancel; the survey it writes then opens as any survey does.
"""

from __future__ import annotations

from pathlib import Path

from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.survey.recording import NAV_TYPES, SONAR_TYPES
from hullplanner_app.core.document.recording_import import import_job, list_job, remove_leftovers
from hullplanner_app.ui.jobs import JobRunner, set_progress_value

MOUNT_FIELDS = (("X", " m"), ("Y", " m"), ("Z", " m"), ("Roll", "°"), ("Pitch", "°"), ("Yaw", "°"))


def _buddy(text: str, widget) -> QtWidgets.QLabel:
    """A form label whose Alt+letter focuses ``widget`` (rows holding a layout get none by themselves)."""
    label = QtWidgets.QLabel(text)
    label.setBuddy(widget)
    return label


class ImportDialog(QtWidgets.QDialog):
    """Signals: ``imported(out_folder, figures)``."""

    imported = QtCore.Signal(str, dict)

    def __init__(self, parent=None, recording: str | None = None):
        super().__init__(parent)
        self.setWindowTitle("Import Recording")
        self.resize(760, 620)
        self.jobs = JobRunner(self, "import")
        self.jobs.progress.connect(lambda f, text: (set_progress_value(self.progress, int(100 * f)),
                                                    self.status.setText(text)))
        self.jobs.failed.connect(self._failed)
        self.jobs.cancelled.connect(self._cancelled)
        self.topics: list[dict] = []
        self.duration_s = 0.0
        self.last_error = ""
        layout = QtWidgets.QVBoxLayout(self)

        row = QtWidgets.QHBoxLayout()
        self.recording = QtWidgets.QLineEdit()
        self.recording.setPlaceholderText("a ROS 1 .bag file or a ROS 2 bag folder")
        self.recording.editingFinished.connect(self._list)
        bag_button = QtWidgets.QPushButton("&Bag File…")
        bag_button.setToolTip("Choose a ROS 1 .bag file")
        bag_button.clicked.connect(self._choose_bag)
        folder_button = QtWidgets.QPushButton("ROS &2 Folder…")
        folder_button.setToolTip("Choose a ROS 2 bag folder (with metadata.yaml; sqlite3 or MCAP)")
        folder_button.clicked.connect(self._choose_folder)
        row.addWidget(QtWidgets.QLabel("Recording"))
        row.addWidget(self.recording, 1)
        row.addWidget(bag_button)
        row.addWidget(folder_button)
        layout.addLayout(row)

        self.table = QtWidgets.QTableWidget(0, 4)
        self.table.setHorizontalHeaderLabels(["Topic", "Type", "Messages", "Time (s)"])
        self.table.horizontalHeader().setSectionResizeMode(1, QtWidgets.QHeaderView.Stretch)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.NoEditTriggers)
        self.table.setSelectionMode(QtWidgets.QAbstractItemView.NoSelection)
        layout.addWidget(self.table, 1)

        form = QtWidgets.QFormLayout()
        self.sonar_topic = QtWidgets.QComboBox()
        self.sonar_topic.setToolTip("The marine_acoustic_msgs/ProjectedSonarImage topic of the imaging sonar")
        form.addRow("&Sonar topic", self.sonar_topic)
        self.nav_topic = QtWidgets.QComboBox()
        self.nav_topic.setToolTip("The vehicle's navigation: nav_msgs/Odometry or geometry_msgs/PoseStamped")
        form.addRow("&Navigation topic", self.nav_topic)
        self.mount_from_tf = QtWidgets.QCheckBox("From /tf_static (and /tf for a moving sonar head)")
        self.mount_from_tf.setChecked(True)
        self.mount_from_tf.setToolTip("Unchecked: type where the sonar sits on the vehicle and how it is turned")
        form.addRow("Mount", self.mount_from_tf)
        mount_row = QtWidgets.QHBoxLayout()
        self.mount = []
        for name, unit in MOUNT_FIELDS:
            box = QtWidgets.QDoubleSpinBox()
            box.setRange(-360.0 if unit == "°" else -10.0, 360.0 if unit == "°" else 10.0)
            box.setDecimals(3 if unit == " m" else 2)
            box.setSuffix(unit)
            box.setToolTip(f"{name}: " + ("metres in the vehicle frame (x forward, y left, z up)" if unit == " m"
                                         else "degrees about the vehicle's axes (all zero: looking ahead, fan "
                                              "horizontal; + pitch looks down)"))
            box.setEnabled(False)
            mount_row.addWidget(QtWidgets.QLabel(name))
            mount_row.addWidget(box)
            self.mount.append(box)
        self.mount_from_tf.toggled.connect(lambda on: [b.setEnabled(not on) for b in self.mount])
        form.addRow("", mount_row)
        window_row = QtWidgets.QHBoxLayout()
        self.start = QtWidgets.QDoubleSpinBox()
        self.end = QtWidgets.QDoubleSpinBox()
        for box, tip in ((self.start, "First ping, seconds from the recording's start"),
                         (self.end, "Last ping, seconds from the recording's start")):
            box.setRange(0.0, 1e7)
            box.setDecimals(1)
            box.setSuffix(" s")
            box.setToolTip(tip)
            window_row.addWidget(box)
        window_row.insertWidget(1, QtWidgets.QLabel("to"))
        form.addRow(_buddy("&Time window", self.start), window_row)
        self.threshold = QtWidgets.QSpinBox()
        self.threshold.setRange(0, 255)
        self.threshold.setValue(35)
        self.threshold.setToolTip("Echoes at or above this intensity (0-255) become points")
        form.addRow("T&hreshold", self.threshold)
        out_row = QtWidgets.QHBoxLayout()
        self.out = QtWidgets.QLineEdit()
        self.out.setToolTip("The survey folder to write (survey.json, frames, intensity, cloud)")
        out_button = QtWidgets.QPushButton("…")
        out_button.clicked.connect(self._choose_out)
        out_row.addWidget(self.out, 1)
        out_row.addWidget(out_button)
        form.addRow(_buddy("Survey &folder", self.out), out_row)
        layout.addLayout(form)

        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 100)
        layout.addWidget(self.progress)
        self.status = QtWidgets.QLabel("Choose a recording.")
        self.status.setWordWrap(True)
        layout.addWidget(self.status)
        buttons = QtWidgets.QHBoxLayout()
        buttons.addStretch(1)
        self.import_button = QtWidgets.QPushButton("&Import")
        self.import_button.setDefault(True)
        self.import_button.setEnabled(False)
        self.import_button.clicked.connect(self.start_import)
        self.cancel_button = QtWidgets.QPushButton("&Cancel")
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(self.cancel)
        close = QtWidgets.QPushButton("Close")
        close.clicked.connect(self.reject)
        for b in (self.import_button, self.cancel_button, close):
            buttons.addWidget(b)
        layout.addLayout(buttons)
        if recording:
            self.set_recording(recording)

    # -- choosing ------------------------------------------------------------
    def _choose_bag(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "ROS 1 bag", "", "ROS 1 bags (*.bag);;All files (*)")
        if path:
            self.set_recording(path)

    def _choose_folder(self) -> None:
        path = QtWidgets.QFileDialog.getExistingDirectory(self, "ROS 2 bag folder")
        if path:
            self.set_recording(path)

    def _choose_out(self) -> None:
        path = QtWidgets.QFileDialog.getSaveFileName(self, "Survey folder", self.out.text())[0]
        if path:
            self.out.setText(path)

    def set_recording(self, path: str) -> None:
        self.recording.setText(str(path))
        self._list()

    def _list(self) -> None:
        path = self.recording.text().strip()
        if not path or self.running or path == getattr(self, "_listed_path", None):
            return  # (editingFinished comes again on every focus change)
        self._listed_path = path
        if not self.out.text().strip() or self.out.text() == getattr(self, "_auto_out", None):
            bag = Path(path)  # a survey folder beside the recording, until the operator names one
            self._auto_out = str(bag.with_name(f"{bag.stem if bag.is_file() else bag.name}-survey"))
            self.out.setText(self._auto_out)
        self.import_button.setEnabled(False)
        self._run(list_job, (path,), self._listed)

    def _listed(self, figures: dict) -> None:
        self.topics = figures["topics"]
        self.duration_s = float(figures["duration_s"])
        self.table.setRowCount(len(self.topics))
        for i, t in enumerate(self.topics):
            span = "" if t["start_s"] is None else f"{t['start_s']:.1f} – {t['end_s']:.1f}"
            for j, text in enumerate((t["topic"], t["type"], f"{t['count']:,}", span)):
                item = QtWidgets.QTableWidgetItem(text)
                if j >= 2:
                    item.setTextAlignment(QtCore.Qt.AlignRight | QtCore.Qt.AlignVCenter)
                self.table.setItem(i, j, item)
        self.table.resizeColumnToContents(0)
        for combo, types in ((self.sonar_topic, SONAR_TYPES), (self.nav_topic, NAV_TYPES)):
            combo.clear()
            for t in self.topics:
                if t["type"] in types:
                    combo.addItem(f"{t['topic']}  ({t['count']:,})", t["topic"])
        self.end.setValue(self.duration_s)
        ok = self.sonar_topic.count() > 0 and self.nav_topic.count() > 0
        self.import_button.setEnabled(ok)
        self.status.setText(f"{len(self.topics)} topics over {self.duration_s:.1f} s." if ok else
                            "This recording has no " + ("sonar image" if not self.sonar_topic.count()
                                                        else "navigation") + " topic to import.")

    # -- importing -----------------------------------------------------------
    @property
    def running(self) -> bool:
        return self.jobs.running

    def settings(self) -> dict:
        start, end = self.start.value(), self.end.value()
        return {"sonar_topic": self.sonar_topic.currentData(), "nav_topic": self.nav_topic.currentData(),
                "mount": None if self.mount_from_tf.isChecked() else [b.value() for b in self.mount],
                "start_s": start if start > 0 else None,
                "end_s": end if end < self.duration_s else None,
                "min_intensity": self.threshold.value()}

    def start_import(self) -> None:
        if self.running or not self.out.text().strip():
            return
        self._out = self.out.text().strip()
        self._run(import_job, (self.recording.text().strip(), self._out, self.settings()), self._imported)

    def _imported(self, figures: dict) -> None:
        self.status.setText(f"Imported {figures['frames']:,} pings, {figures['points']:,} points"
                            + (f" ({figures['dropped_pings']} pings dropped)" if figures["dropped_pings"] else "")
                            + f" in {figures['seconds']:.1f} s.")
        self.imported.emit(self._out, figures)
        self.accept()

    def cancel(self) -> None:
        self.jobs.cancel()

    def _run(self, func, args: tuple, done) -> None:
        """rosbags reading is pure Python (it would hold the GIL in a thread): a worker process."""
        self.progress.setValue(0)
        self.cancel_button.setEnabled(True)
        self.import_button.setEnabled(False)
        self.jobs.start(func, *args, mode="process", what="The import",
                        on_finished=lambda result: (self._idle(), done(result)))

    def _idle(self) -> None:
        self.cancel_button.setEnabled(False)
        self.import_button.setEnabled(self.sonar_topic.count() > 0 and self.nav_topic.count() > 0)

    def _failed(self, sentence: str) -> None:
        self._idle()
        if self.table.rowCount() == 0:
            self._listed_path = None  # a recording that could not be listed may be retried
        self.last_error = sentence
        self.status.setText(sentence)

    def _cancelled(self) -> None:
        self._idle()
        if getattr(self, "_out", None):
            remove_leftovers(self._out)  # the killed worker could not tidy up
        self.status.setText("Cancelled; nothing was written.")
        self.progress.setValue(0)

    def reject(self) -> None:
        self.cancel()
        super().reject()
