"""Trainer node ``trainer``: trains on probe data when told and hands the result to the controller.

Service ``~/train`` (std_srvs/Trigger) trains on the ``data`` parameter, one record or a list of them
trained as one controller (or the last path announced on ``probe/done``); with
``train_on_probe_done`` it also trains when the probe announces completion.
A certified result is written to ``out_dir`` and its ``ifir.yaml`` text published on
``controller/update`` (String, transient local) for the controller's bumpless hot swap. A failed or
uncertified training publishes nothing, leaves ``out_dir`` untouched (an uncertified result goes to
``out_dir/rejected``) and says why in the log and the service response.

A record is refused before training when it is marked invalid (the probe marks a record during
which the robot aborted) or when its output y was not excited (a braked arm: y is noise while u is
the probe's command). Nothing a request brings kills the node: every failure is answered with the
named error, and the node stays up.
"""
import os

from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ifir_ros.core.errors import IfirError, InputError
from ifir_ros.params.nodes import TRAINER_SCHEMA, trainer_config
from ifir_ros.core.training.pipeline import train
from ifir_ros.formats.probe_bag import read_record
from ifir_ros.core.training.limits import check_record, named_by
from ifir_ros.formats.output_set import write_outputs
from ifir_ros.nodes.overrides import declare_overrides
from ifir_ros.nodes.common import (LATCHED_QOS, ConfigRefused, declare_schema, run_node,
                                   schema_callback)

__all__ = ['TrainerNode', 'main']

class TrainerNode(Node):
    """The trainer as a ROS node (see the module docstring)."""

    def __init__(self):
        super().__init__('trainer', automatically_declare_parameters_from_overrides=False)
        declare_overrides(self, TRAINER_SCHEMA)
        values = declare_schema(self, TRAINER_SCHEMA, dynamic=('data',))
        try:
            self.config = trainer_config(values)
        except InputError as exc:
            raise ConfigRefused(exc.field, exc.message) from None
        self.data_paths = values['data']
        self.pub_update = self.create_publisher(String, 'controller/update', LATCHED_QOS)
        self.create_service(Trigger, '~/train', self.on_train)
        self.create_subscription(String, 'probe/done', self.on_probe_done, LATCHED_QOS)
        self.add_on_set_parameters_callback(schema_callback(TRAINER_SCHEMA, self._apply_param))
        self.get_logger().info(f"trainer ready (order {values['order']}, ts {values['ts']:g} s)")

    def _apply_param(self, name, value):
        if name != 'data':
            raise InputError(name, 'read-only at run time')
        self.data_paths = value

    def on_train(self, request, response):
        response.success, response.message = self.train(self.data_paths)
        return response

    def on_probe_done(self, msg):
        self.data_paths = [msg.data]
        if self.config['train_on_probe_done']:
            self.train(self.data_paths)

    def train(self, paths):
        """Train on the records at ``paths``; returns (success, message) and logs the outcome
        (never raises)."""
        try:
            return self._train(paths)
        except IfirError as exc:
            return self._refuse(f'training failed: {exc}')
        except OSError as exc:
            return self._refuse(f'training failed: out_dir: cannot write into '
                                f"{self.config['out_dir']}: {exc.strerror or exc}")
        except (MemoryError, ValueError, TypeError, ArithmeticError) as exc:
            return self._refuse(f'training failed: data: {type(exc).__name__}: {exc}')

    def _train(self, paths):
        log = self.get_logger()
        if not paths:
            return self._refuse('no data: set the data parameter or run the probe first')
        records = []
        for path in paths:
            record = read_record(path)
            named_by(path, check_record, record)
            log.info(f'training on {path} ({record.n} samples at {record.ts:g} s)')
            records.append(record)
        result = train(records, self.config.training, progress=log.info)
        spec = result.specs['ifir']
        certified = bool(spec.passivity.get('certified', False))
        out_dir = self.config['out_dir'] if certified else os.path.join(self.config['out_dir'],
                                                                        'rejected')
        paths = write_outputs(result, out_dir)
        if not certified:
            return self._refuse(f'the trained iFIR is not certified passive (written to {out_dir} '
                                'for inspection)')
        with open(paths['ifir'], encoding='utf-8') as f:
            self.pub_update.publish(String(data=f.read()))
        text = f"trained: {paths['ifir']} published on controller/update"
        log.info(text)
        return True, text

    def _refuse(self, why):
        text = f'{why}; keeping the current controller'
        self.get_logger().error(text)
        return False, text


def main(args=None):
    run_node(TrainerNode, args)


if __name__ == '__main__':
    main()
