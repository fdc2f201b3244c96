"""ServiceThread: a service answered by a thread of its own, with no executor spinning its
node at all, over DDS to a client in another context; a request that fails is logged and
the next one still answered, and so is one after the context has shut down; stop ends the
thread (it joins), and a second stop does nothing."""
import pytest
import rclpy
from rclpy.context import Context
from std_srvs.srv import Trigger

from mt_robot.ros.direct_take import ServiceThread, TakenByOwner

pytestmark = pytest.mark.ros  # starts processes or DDS participants


def test_a_service_thread_answers_without_an_executor_and_survives_a_failed_request(
        ros_node, capfd):
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("served_by_its_thread", context=context)
    calls = []

    def on_request(request, response):
        calls.append(len(calls))
        if len(calls) == 1:
            raise RuntimeError("the first request fails")
        response.success, response.message = True, f"answer {len(calls)}"
        return response

    server = ServiceThread(node, node.create_service(
        Trigger, "~/ask", on_request, callback_group=TakenByOwner())).start()
    try:
        with pytest.raises(AssertionError, match="timed out"):
            ros_node.call(Trigger, "/served_by_its_thread/ask", Trigger.Request(), timeout=3.0)
        response = ros_node.call(Trigger, "/served_by_its_thread/ask", Trigger.Request())
        assert response.success and response.message == "answer 2" and calls == [0, 1]
        assert "/served_by_its_thread/ask: request failed" in capfd.readouterr().err
        # shut down (SIGTERM): a node winding down still answers until stop()
        rclpy.shutdown(context=context)
        response = ros_node.call(Trigger, "/served_by_its_thread/ask", Trigger.Request())
        assert response.message == "answer 3"
    finally:
        server.stop()
        server.stop()   # once is enough
        node.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
