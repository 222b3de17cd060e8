//! The SRDF's planning groups (MoveIt's semantic robot description): a group that is a
//! `<chain base_link tip_link/>` names the chain a request's `group_name` plans, and the first
//! such group's tip is the robot's default TCP link where its side file names none
//! ([`super::urdf`]). The SRDF's `disable_collisions` are read by [`super::self_collision`].

/// A planning group given as a chain.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct PlanningGroup {
    pub name: String,
    pub base_link: String,
    pub tip_link: String,
}

/// The chain groups of an SRDF text, in file order (groups of joints, links or subgroups
/// are not chains and are left out).
///
/// # Errors
/// The text is not XML, or a `<chain>` lacks `base_link` or `tip_link`.
pub fn chain_groups(text: &str) -> Result<Vec<PlanningGroup>, String> {
    let doc = roxmltree::Document::parse(text).map_err(|e| format!("not valid XML: {e}"))?;
    let mut out = Vec::new();
    for group in doc.descendants().filter(|n| n.has_tag_name("group")) {
        let name = group.attribute("name").unwrap_or_default();
        for chain in group.children().filter(|n| n.has_tag_name("chain")) {
            let (Some(base), Some(tip)) =
                (chain.attribute("base_link"), chain.attribute("tip_link"))
            else {
                return Err(format!(
                    "group `{name}`: a <chain> element needs base_link and tip_link"
                ));
            };
            out.push(PlanningGroup {
                name: name.to_owned(),
                base_link: base.to_owned(),
                tip_link: tip.to_owned(),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chains_are_read_in_order_and_other_groups_left_out() {
        let text = r#"<robot name="r">
            <group name="hand"><link name="hand"/></group>
            <group name="arm"><chain base_link="base" tip_link="flange"/></group>
            <group name="arm_tool"><chain base_link="base" tip_link="tool"/></group>
        </robot>"#;
        let groups = chain_groups(text).expect("parses");
        assert_eq!(
            groups.iter().map(|g| g.name.as_str()).collect::<Vec<_>>(),
            ["arm", "arm_tool"]
        );
        assert_eq!(groups[0].tip_link, "flange");
        assert!(
            chain_groups(r#"<robot><group name="g"><chain base_link="b"/></group></robot>"#)
                .expect_err("no tip")
                .contains("tip_link")
        );
        assert!(chain_groups("<robot").is_err());
    }
}
