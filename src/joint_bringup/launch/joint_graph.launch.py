"""ROS 2 launch file of the joint graph (for users with a ROS 2 install and launch_ros).

    ros2 launch joint_bringup joint_graph.launch.py mode:=lockstep duration_s:=3.0 bag:=bags/run1
    ros2 launch joint_bringup joint_graph.launch.py reaction:=true     # with fault management

Starts the recorder (unless ``record:=false``), the FDI node (joint_fdi ``fdi``), the sensor
publishers, the torque controller and the plant, all with the same parameter file; the plant
ends the run after ``duration_s`` and the launch shuts the rest down (SIGINT).  With
``grouping:=loop`` (default) the plant, the sensors and the controller share one process
(joint_bringup's ``joint_container``, one executor: the closed loop costs about half the CPU);
``grouping:=separate`` starts each node in its own process, as ``ros2 run`` does. Without ``ros2
launch`` use the ``run_graph`` console script, which does the same and also checks the recording
and writes the plots.  With ``reaction:=true`` the fault-management ``supervisor`` (joint_fdi)
maps the FDI's verdict to an action that the controller carries out (the plant does not wait for
the supervisor here; its action topic is latched, ``run_graph --reaction on`` waits for it).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from joint_msgs_py import names
from joint_msgs_py.bag.layout import new_bag_path


def generate_launch_description():
    params = os.path.join(get_package_share_directory('joint_sim'), 'config',
                          'joint_params.yaml')
    params_file = LaunchConfiguration('params_file')
    record = LaunchConfiguration('record')
    observers = LaunchConfiguration('observers')
    reaction = LaunchConfiguration('reaction')
    grouping = LaunchConfiguration('grouping')
    # loop_recorder without a recorder (record:=false) is the loop
    looped = IfCondition(PythonExpression(["'", grouping, "' == 'loop' or ('", grouping,
                                           "' == 'loop_recorder' and '", record,
                                           "' != 'true')"]))
    with_recorder = IfCondition(PythonExpression(["'", grouping, "' == 'loop_recorder' and '",
                                                  record, "' == 'true'"]))
    separate = IfCondition(PythonExpression(["'", grouping, "' == 'separate'"]))
    recorder_alone = IfCondition(PythonExpression(["'", record, "' == 'true' and '", grouping,
                                                   "' != 'loop_recorder'"]))
    recorder_params = {'bag_path': LaunchConfiguration('bag'), 'params_file': params_file,
                       'compression': LaunchConfiguration('bag_compression')}
    common = [params_file, {'observers': observers}]
    # with the reaction the plant is paced by the FDI (lock-step: the action's plant time must
    # not depend on the machine's load); a string even when empty ('' = no pacing)
    pace = PythonExpression(["'", names.TOPIC_FDI_FLAGS, "' if '", reaction, "' == 'true' and '",
                             LaunchConfiguration('mode'), "' == 'lockstep' else ''"])
    plant_params = {'mode': LaunchConfiguration('mode'),
                    'duration_s': LaunchConfiguration('duration_s'),
                    'pace_topic': ParameterValue(pace, value_type=str),
                    'wait_faults': True,
                    'wait_for': [names.NODE_SENSORS, names.NODE_CONTROLLER, names.NODE_FAULTS,
                                 names.NODE_FDI]}
    plant = Node(package='joint_sim', executable='plant', name=names.NODE_PLANT, output='screen',
                 parameters=common + [plant_params], condition=separate)
    # the closed loop in one process: no name= (it would rename every node of the process);
    # the parameters go to all three ('/**'), each node takes the ones it declares
    loop = Node(package='joint_bringup', executable='joint_container', output='screen',
                arguments=['sensors', 'controller', 'plant'], condition=looped,
                parameters=common + [{**plant_params, 'reaction': reaction}])
    # ... with the recorder: it records the loop's topics as in-process readers and, at the
    # plant's end, goes on recording until the FDI's last outputs are in (its drain)
    loop_recorder = Node(package='joint_bringup', executable='joint_container', output='screen',
                         arguments=['recorder', 'sensors', 'controller', 'plant'],
                         condition=with_recorder,
                         parameters=common + [{**plant_params, 'reaction': reaction,
                                               **recorder_params}])
    helpers = [
        Node(package='joint_faults', executable='fault_manager', name=names.NODE_FAULTS,
             output='screen', parameters=[{'observers': observers,
                                           'scenario_file': LaunchConfiguration(
                                               'scenario_file')}]),
        Node(package='joint_sim', executable='recorder', name='joint_recorder', output='screen',
             condition=recorder_alone,
             # log time: the newest recorded /clock stamp (no time-source subscription)
             parameters=[recorder_params]),
        # the FDI: shipped FDI parameters and thresholds, times from the message stamps
        Node(package='joint_fdi', executable='fdi', name=names.NODE_FDI, output='screen',
             parameters=[{'observers': observers}]),
        # sensors and controller take their times from the message stamps (no /clock needed)
        Node(package='joint_sim', executable='sensors', name=names.NODE_SENSORS, output='screen',
             parameters=common + [{'wait_faults': True}], condition=separate),
        Node(package='joint_fdi', executable='supervisor', name=names.NODE_SUPERVISOR,
             output='screen', condition=IfCondition(reaction),
             parameters=[{'observers': observers}]),
        Node(package='joint_sim', executable='controller', name=names.NODE_CONTROLLER,
             output='screen', parameters=common + [{'reaction': reaction}], condition=separate),
    ]
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=params),
        DeclareLaunchArgument('mode', default_value='lockstep',
                              description="'lockstep' or 'realtime'"),
        DeclareLaunchArgument('duration_s', default_value='3.0'),
        DeclareLaunchArgument('record', default_value='true'),
        DeclareLaunchArgument('observers', default_value='1',
                              description='monitor nodes every publisher waits for (recorder)'),
        # a folder no other run uses (a second launch must not meet "folder exists")
        DeclareLaunchArgument('bag', default_value=str(new_bag_path('launch')),
                              description='bag folder (default: bags/<date>_<time>_<pid>_'
                              'launch)'),
        DeclareLaunchArgument('bag_compression', default_value='zstd',
                              description="chunk compression of the bag: 'zstd' or 'none'"),
        DeclareLaunchArgument('scenario_file', default_value='',
                              description='fault scenario YAML ("" = none)'),
        DeclareLaunchArgument('reaction', default_value='false',
                              description='fault management: supervisor + controller reaction'),
        DeclareLaunchArgument('grouping', default_value='loop',
                              description="'loop': plant, sensors and controller in one process; "
                              "'loop_recorder': the recorder with them; 'separate': every node "
                              'its own'),
        *helpers,
        plant,
        loop,
        loop_recorder,
        # the run ends with the plant; and a process the graph cannot run without that ends
        # first (a recorder refusing its folder, an FDI refusing its parameters) ends the
        # launch at once instead of leaving the plant waiting for it
        *[RegisterEventHandler(OnProcessExit(target_action=action,
                                             on_exit=[EmitEvent(event=Shutdown())]))
          for action in (plant, loop, loop_recorder, *helpers)],
    ])
