"""What a run leaves behind: the run folder, the report and its figures, the CI gate."""


