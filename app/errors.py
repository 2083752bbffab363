"""Errors the services raise for a request that cannot be served; each carries its HTTP status.

They are ValueErrors (the project's convention for user errors) with messages that say what was
wrong and what to do. The messages are constants so tests can assert them.
"""

from __future__ import annotations

__all__ = [
    "Conflict",
    "Forbidden",
    "Gone",
    "Invalid",
    "NotFound",
    "ServiceError",
    "StudyFull",
    "Unauthenticated",
    "Msg",
]


class Msg:
    NO_SESSION = ("No participant session for this study in this browser; open the study link "
                  "again to continue.")
    UNKNOWN_STUDY = "There is no study at this address; check the link you were given."
    STUDY_CLOSED = "This study is not taking part in new participants at the moment."
    STUDY_FULL = "This study has all the participants it needs; thank you for your interest."
    UNKNOWN_TRIAL = "No such trial for this participant; reload the page to get the current trial."
    NOT_ISSUED = "This trial has not been shown yet; reload the page to get the current trial."
    ALREADY_ANSWERED = ("This trial was already answered; an answer cannot be changed. Reload the "
                        "page to continue with the next trial.")
    KEY_REUSED = "This idempotency_key was already used for another trial; send a new key per answer."
    NOT_IN_TASK = "The trials are not open at this step of the study; reload the page to continue."
    WITHDRAWN = "You have withdrawn from this study; your answers were deleted."
    CROSS_SITE = ("This request came from another web site, so it was refused. Open the study (or "
                  "the researcher page) from its own link and try again.")
    BAD_CSRF = "The form or request has expired or did not come from this site; reload the page and try again."
    REPEAT_WORKER = "Our records show you have already taken part in this study, so you cannot take part again."
    OTHER_ATTEMPT_MTURK = (
        "This worker id already has a session of this study under another assignment, so this one "
        "cannot open it. Continue in the browser where you started (or from the link of that "
        "assignment); if you returned that HIT and accepted it again, open the study in the "
        "browser where you started it.")
    OTHER_ATTEMPT_PROLIFIC = (
        "This Prolific id already has a session of this study from another Prolific session, so "
        "this link cannot open it. Continue in the browser where you started, or open the study "
        "from the link of that Prolific session.")
    TRIALS_LEFT = "Please finish all the videos first."
    CONFIDENCE_NOT_MOVED = ("Please move the slider to say how sure you are before submitting "
                            "(this study asks for it; confidence_moved must be true).")
    MEDIA_NOT_FOUND = "No such video or picture."
    MEDIA_FORBIDDEN = ("This video or picture is shown only in the session it was issued to (a "
                       "review video only after its trial is answered); reload the page.")


class ServiceError(ValueError):
    """A request that cannot be served; ``status_code`` is the HTTP status it is answered with
    (a subclass names its own: ``class Gone(ServiceError, status=410)``)."""

    status_code = 400

    def __init_subclass__(cls, status: int | None = None, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if status is not None:
            cls.status_code = status

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class Invalid(ServiceError, status=422):
    """A value the request sent is not acceptable (a form field, an answer, an entry link)."""


class Unauthenticated(ServiceError, status=401):
    """The request carries no valid session (a participant's or the researcher's)."""


class Forbidden(ServiceError, status=403):
    """The request is refused as it stands: an expired or cross-site form, another session's media,
    a closed study."""


class NotFound(ServiceError, status=404):
    """No such study, trial or file."""


class Conflict(ServiceError, status=409):
    """The request does not fit the state it meets: a step that is not open, a trial already
    answered or not yet shown, a consent text changed since the page was loaded."""


class Gone(ServiceError, status=410):
    """The participant withdrew."""


class StudyFull(ServiceError, status=409):
    """Every condition has the participants it needs."""
