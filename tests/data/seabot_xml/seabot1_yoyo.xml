<?xml version="1.0"?>
<!-- A yo-yo mission in the first SeaBot's XML dialect (ROS 1, seabot_mission), written
     for the tests of `seabotd mission import`: a surface leg to a GNSS target, a loop
     that goes 2.5 m deeper each time, a stop on the bottom, and a fixed-time surfacing. -->
<mission id="3">
	<offset>
		<start_time_utc>
			<year>2021</year>
			<month>06</month>
			<day>14</day>
			<hour>09</hour>
			<min>30</min>
		</start_time_utc>
	</offset>

	<paths type="0">
		<!-- Leg 1: at the surface, drive to the first station -->
		<waypoint>
			<duration>240</duration>
			<north>6805702</north>
			<east>253250</east>
			<depth>0</depth>
		</waypoint>

		<loop number="3" depth_increment="2.5">
			<waypoint>
				<duration>600</duration>
				<depth>4.0</depth>
				<limit_velocity>0.03</limit_velocity>
				<approach_velocity>0.5</approach_velocity>
				<depth>6.0</depth>
			</waypoint>
			<waypoint>
				<duration>300</duration>
				<depth>1.0</depth>
				<seafloor_landing>False</seafloor_landing>
			</waypoint>
		</loop>

		<waypoint>
			<duration>900</duration>
			<depth>12.0</depth>
			<limit_velocity>0.02</limit_velocity>
			<seafloor_landing>true</seafloor_landing>
			<enable_thrusters>False</enable_thrusters>
		</waypoint>

		<!-- Back at the surface two hours after the start, at the recovery point -->
		<waypoint>
			<duration_since_start>7200</duration_since_start>
			<depth>0.0</depth>
			<east>253310</east>
			<north>6805655</north>
		</waypoint>
	</paths>
</mission>
