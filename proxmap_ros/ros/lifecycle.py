"""Managed (lifecycle) nodes: configure runs the node's ``setup()``, cleanup undoes it.

The package's nodes derive from ``ManagedNode``, an ``rclpy.lifecycle.LifecycleNode``: rclpy
offers the lifecycle services and the state machine, and this class only says what each
transition does to a node written as one ``setup()`` method. Two places reach into rclpy's
private members, each in one function below with its reason, and ``test/test_lifecycle.py``
fails if rclpy changes either.
"""

from __future__ import annotations

from typing import Any, Callable, ClassVar, Iterable

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter

from .diagnostics import NodeDiagnostics
from .errors import StartupError
from .parameters import as_parameters, declare
from .time_jumps import watch_time_jumps


def answer_invalid_transitions(node: LifecycleNode) -> None:
    """A ChangeState request for a transition the current state lacks gets success=false.

    rclpy 7.1 raises inside the service callback instead, so the caller (a lifecycle manager,
    a script) waited for an answer that never came, and the executor counted a callback error.
    rclpy offers no hook for this, so the private ``_service_change_state`` is wrapped here.
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    service = node._service_change_state
    original = service.callback

    def change_state(request, response):
        try:
            return original(request, response)
        except _rclpy.RCLError:
            response.success = False
            return response

    service.callback = change_state


def current_state_label(node: LifecycleNode) -> str:
    """The state's label ('unconfigured', 'inactive', 'active', 'finalized', or a transition's).

    rclpy keeps it in the private ``_state_machine``; its public way is a service call to
    oneself, which a node cannot make from inside its own callbacks.
    """
    return node._state_machine.current_state[1]


class ManagedNode(LifecycleNode):
    """Base of the package's nodes: a lifecycle node whose transitions run ``setup()``.

    A subclass names itself (``NODE_NAME``) and does all of its set-up in ``setup()``; the
    transitions then do what a managed node should:

    - configure: ``setup()`` (parameters, the model, publishers, subscriptions, timers), so a
      bad parameter or model fails the transition (and, under autostart, stops the process with
      one line and exit 2);
    - activate: input is processed and published; while not active every subscription created in
      ``setup()`` drops its messages, counted, except that the node's ``on_inactive_message``
      sees them (the governor answers each cmd_vel_in with a zero: it passes zero); tf and the
      node's ``LIFECYCLE_OPEN_TOPICS`` (state such as the governor's plan) stay open;
    - deactivate: back to dropping; ``on_deactivated()`` runs (the governor sends one zero now);
    - cleanup / shutdown: every publisher, subscription, timer, service, client and parameter
      callback that ``setup()`` created is destroyed, and ``teardown()`` stops the node's own
      threads; parameters stay declared with their values (rclpy cannot undeclare read-only
      ones), so a new configure reads them again.

    Parameter ``autostart`` (read-only, default true) configures and activates the node inside
    its constructor, so console scripts, the composition and tests get a running node;
    ``autostart:=false`` leaves it unconfigured for launch or nav2's lifecycle_manager
    (docs/nodes/lifecycle.md). Constructible in-process like every node of the package:
    ``SpeedGovernor(parameter_overrides={'min_scale': 0.3}, context=ctx)``.
    """

    NODE_NAME: ClassVar[str] = ""
    #: topics that carry state rather than work: open while inactive (see the class doc)
    LIFECYCLE_OPEN_TOPICS: ClassVar[tuple[str, ...]] = ()

    _ENTITIES = (
        ("publishers", "destroy_publisher"),
        ("subscriptions", "destroy_subscription"),
        ("timers", "destroy_timer"),
        ("services", "destroy_service"),
        ("clients", "destroy_client"),
        ("guards", "destroy_guard_condition"),
    )

    def __init__(
        self,
        node_name: str | None = None,
        *,
        namespace: str | None = None,
        context=None,
        parameter_overrides: dict[str, Any] | Iterable[Parameter] | None = None,
        **parameters: Any,
    ):
        self._configuring = False  # setup() runs only inside on_configure
        self._active = False
        self._created: list[tuple[str, Any]] = []
        self._created_callbacks: list[Callable] = []
        self.configure_error: BaseException | None = None
        self.inactive_messages = 0
        overrides = as_parameters(parameter_overrides) + as_parameters(parameters)
        super().__init__(
            node_name or self.NODE_NAME,
            namespace=namespace,
            context=context,
            parameter_overrides=overrides,
        )
        answer_invalid_transitions(self)
        self.time_jumps = 0
        self._jump_handle = watch_time_jumps(self, self._time_jumped)
        self.autostart = declare(
            self,
            "autostart",
            True,
            "configure and activate at start-up (false: wait for a lifecycle manager)",
            read_only=True,
        )
        if self.autostart:
            self.start()
        else:
            self.get_logger().info(
                "unconfigured: waiting for a lifecycle manager (autostart is false)"
            )

    def _time_jumped(self, delta_s: float) -> None:
        if self.get_clock().now().nanoseconds - delta_s * 1e9 <= 0:
            return  # simulated time starting (the first /clock): no timeline to leave yet
        self.time_jumps += 1
        direction = "back" if delta_s < 0 else "forward"
        self.get_logger().warning(
            f"the clock jumped {direction} by {abs(delta_s):.2f} s (a looped bag, a simulator "
            "reset): history keyed by time is cleared"
        )
        self._restart_monitors()
        self.on_time_jump(delta_s)

    def _restart_monitors(self) -> None:
        diag = getattr(self, "diag", None)
        if isinstance(diag, NodeDiagnostics):
            for monitor in diag.monitors:
                monitor.restart()

    @property
    def lifecycle_state(self) -> str:
        """'unconfigured', 'inactive', 'active' or 'finalized' (a transition's name in between)."""
        return current_state_label(self)

    def start(self) -> None:
        """Configure and activate now; the configure error is raised (StartupError: exit 2)."""
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise self.configure_error or StartupError("configure failed")
        self.trigger_activate()

    def setup(self) -> None:
        """The node's whole set-up, run by the configure transition."""
        raise NotImplementedError

    def create_subscription(self, msg_type, topic, callback, *args: Any, **kwargs: Any):
        # the node's own inputs; rclpy's (/clock, parameter events) stay open, and so do the
        # topics that carry state rather than work (tf, a node's LIFECYCLE_OPEN_TOPICS): a latched
        # /tf_static or a plan sent once while inactive must not be lost by the time of activation
        open_topics = ("/tf", "/tf_static", "tf", "tf_static") + self.LIFECYCLE_OPEN_TOPICS
        if self._configuring and topic not in open_topics:
            inner = callback

            def callback(msg, _topic=topic):
                if self._active:
                    return inner(msg)
                self.inactive_messages += 1
                self.on_inactive_message(_topic, msg)

        return super().create_subscription(msg_type, topic, callback, *args, **kwargs)

    def add_on_set_parameters_callback(self, callback):
        # a callback added by setup() goes with the rest of what setup() made, on cleanup
        if self._configuring:
            self._created_callbacks.append(callback)
        return super().add_on_set_parameters_callback(callback)

    # -- what a node may add to the transitions (no-ops here) --

    def on_inactive_message(self, topic: str, msg: Any) -> None:
        """A message on one of the node's inputs arrived while the node is not active."""

    def on_deactivated(self) -> None:
        """The node just left the active state (the governor sends one zero)."""

    def teardown(self) -> None:
        """Stop what ``setup()`` started besides rclpy entities (the predictor's thread)."""

    def before_exit(self) -> None:
        """The process is about to end, the context still lives (the governor sends a zero)."""

    def on_time_jump(self, delta_s: float) -> None:
        """The node's clock jumped by ``delta_s``: forget history keyed by time."""

    # -- transitions --

    def on_configure(self, state):
        before = {attr: set(getattr(self, attr)) for attr, _ in self._ENTITIES}
        self._created_callbacks = []
        self.configure_error = None
        self._configuring = True
        try:
            self.setup()
        except Exception as err:  # noqa: BLE001 - the transition fails; autostart re-raises it
            self.configure_error = err
            ok = False
        else:
            ok = True
        finally:
            self._configuring = False
            self._created = [
                (destroy, entity)
                for attr, destroy in self._ENTITIES
                for entity in getattr(self, attr)
                if entity not in before[attr]
            ]
        if ok:
            if isinstance(getattr(self, "diag", None), NodeDiagnostics):
                self.diag.values["lifecycle"] = lambda: self.lifecycle_state
                self.diag.values["time_jumps"] = lambda: self.time_jumps
                self.diag.values["inactive_messages"] = lambda: self.inactive_messages
            return TransitionCallbackReturn.SUCCESS
        if not getattr(self, "autostart", False):  # under autostart the caller reports it, once
            self.get_logger().error(f"configure failed: {self.configure_error}")
        self._release()
        return TransitionCallbackReturn.FAILURE

    def on_activate(self, state):
        self._active = True
        self._restart_monitors()  # what arrived while inactive was dropped here, not lost
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        self._active = False
        self.on_deactivated()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        if self._active:
            self.on_deactivate(state)
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state):
        self._active = False
        self._release()
        return TransitionCallbackReturn.SUCCESS  # back to unconfigured, ready to configure again

    def _release(self) -> None:
        """Undo what setup() created (see the class doc)."""
        self._active = False
        self.teardown()
        for destroy, entity in reversed(self._created):
            getattr(self, destroy)(entity)
        for callback in self._created_callbacks:
            self.remove_on_set_parameters_callback(callback)
        self._created, self._created_callbacks = [], []
        if hasattr(self, "_proxmap_choices"):
            del self._proxmap_choices  # its callback was one of those just removed
