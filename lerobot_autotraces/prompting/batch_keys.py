"""Keys of the batch entries the prompt step writes and the policy reads."""

# Model inputs the prompt step adds to the batch. Questions (the prompt alone, where generation starts)
# are always encoded, so inference never sees an answer whatever keys the batch carries; the teacher-forced
# examples of stage 2 (trajectory) and stage 1 (rationale) only when the batch holds their answers.
QUESTION_PREFIX = "autotraces.question."
RATIONALE_QUESTION_PREFIX = "autotraces.rationale_question."
TRAJECTORY_PREFIX = "autotraces.trajectory."
RATIONALE_PREFIX = "autotraces.rationale."
INDEX_KEY = "autotraces.index"
# The prompt step's settings, sent with every batch: the policy refuses prompts its config did not ask for.
PROMPT_SETTINGS_KEY = "autotraces.prompt_settings"
RATIONALE_KEY = "autotraces_rationale"
# Root of the dataset whose rationales the batch carries (the policy checks it trains on that dataset).
RATIONALE_SOURCE_KEY = "autotraces.rationale_source"
# Per-sample horizon a caller asks for at inference, passed as batch["info"]["horizon"]
# (LeRobot keeps `info` through the pipeline but drops unknown top-level keys).
HORIZON_KEY = "horizon"
