"""The ``on_exit`` handler the package's launch files give every node they require.

``Shutdown`` alone makes ``ros2 launch`` return 0 whatever the node's exit code: Jazzy's
``LaunchService.run_async`` returns 0 after any shutdown event, with or without a reason. It
returns 1 when an event handler raises: ``run_async`` catches the exception, logs it, shuts the
launch down and sets its return code to 1. So `required_node_exit` raises for a node that exits
with a non-zero code, and only asks for the shutdown after a clean exit. ``launch`` is imported when
the handler runs, so this module imports on machines without it (``ifir_launch`` serves those).
"""

__all__ = ['required_node_exit']


def required_node_exit(event, context):
    """``on_exit`` of a required node: stop the graph; fail the launch when the node failed.

    Parameters
    ----------
    event : launch.events.process.ProcessExited
        Its ``returncode`` and ``process_name``.
    context : launch.LaunchContext
        Unused.

    Returns
    -------
    list of launch.actions.Shutdown
        After a clean exit.

    Raises
    ------
    RuntimeError
        After a non-zero exit (``ros2 launch`` then returns 1).
    """
    if event.returncode != 0:
        raise RuntimeError(f'required node {event.process_name} exited with code {event.returncode}')
    from launch.actions import Shutdown
    return [Shutdown(reason=f'required node {event.process_name} exited')]
