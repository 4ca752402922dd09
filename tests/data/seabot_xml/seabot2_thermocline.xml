<?xml version="1.0"?>

<!-- A thermocline survey in the SeaBot 2 XML dialect (ROS 2, seabot2_mission), written
     for the tests of `seabotd mission import`: depth steps in nested loops, then the
     temperature modes (the profile becomes a yoyo), a seafloor landing and a GNSS
     profile, which seabotd cannot express yet. -->
<mission>
    <offset>
        <start_time_utc>
            <year>2024</year>
            <month>10</month>
            <day>08</day>
            <hour>19</hour>
            <min>05</min>
        </start_time_utc>
    </offset>

    <description>Thermocline survey (importer test)</description>

    <paths>
        <waypoint_depth>
            <duration>300</duration>
            <depth>0.0</depth>
        </waypoint_depth>

        <loop number="2" depth_increment="1.5">
            <waypoint_depth>
                <duration>900</duration>
                <depth>6.0</depth>
                <limit_velocity>0.1</limit_velocity>
            </waypoint_depth>
            <loop number="3">
                <waypoint>
                    <duration>120</duration>
                    <depth>9.0</depth>
                </waypoint>
                <waypoint_depth>
                    <duration>120</duration>
                    <depth>7.0</depth>
                </waypoint_depth>
            </loop>
        </loop>

        <temperature_keeping>
            <duration>1800</duration>
            <temperature>12.5</temperature>
            <limit_velocity>0.1</limit_velocity>
        </temperature_keeping>

        <temperature_profile>
            <duration>1200</duration>
            <temperature_high>16</temperature_high>
            <temperature_low>11</temperature_low>
            <depth_min>3</depth_min>
            <depth_max>15</depth_max>
            <max_delay>200</max_delay>
        </temperature_profile>

        <seafloor_landing>
        </seafloor_landing>

        <gnss_profile>
            <duration>600</duration>
            <east>253180</east>
            <north>6805630</north>
        </gnss_profile>

        <waypoint_depth>
            <duration_since_start>9000</duration_since_start>
            <depth>0.0</depth>
        </waypoint_depth>
    </paths>
</mission>
