use super::*;

#[test]
fn unknown_fields_are_refused_and_defaults_fill_in() {
    let s: RenderSettings = serde_json::from_str(r#"{"method":"hemicache","spp":2}"#).unwrap();
    assert_eq!(s.method, Method::Hemicache);
    assert_eq!(s.spp(), 2);
    assert_eq!(s.max_depth, 64);
    // frame and fps are left out of the JSON when unset, so existing settings read the same.
    assert!(!serde_json::to_string(&s).unwrap().contains("fps"));
    let s: RenderSettings = serde_json::from_str(r#"{"frame":12,"fps":30}"#).unwrap();
    assert_eq!((s.frame, s.fps), (Some(12), Some(30.0)));
    let e = serde_json::from_str::<RenderSettings>(r#"{"sppp":2}"#).unwrap_err().to_string();
    assert!(e.contains("sppp"), "{e}");
}

#[test]
fn look_at_settings_parse_and_validate() {
    assert_eq!(parse_vec3("1, -2.5,3").unwrap(), [1.0, -2.5, 3.0]);
    assert!(parse_vec3("1,2").unwrap_err().contains("X,Y,Z"));
    assert!(parse_vec3("1,x,3").unwrap_err().contains("'x'"));
    assert!(parse_vec3("1,inf,3").unwrap_err().contains("finite"));
    let s: RenderSettings = serde_json::from_str(r#"{"look_from":[0,1,5],"look_at":[0,1,0],"fov":40}"#).unwrap();
    assert_eq!(s.look_from, Some([0.0, 1.0, 5.0]));
    assert!(s.validate().is_ok());
    let s = RenderSettings { look_from: Some([0.0; 3]), ..Default::default() };
    assert!(s.validate().unwrap_err().contains("together"));
    let s = RenderSettings { look_from: Some([0.0; 3]), look_at: Some([0.0; 3]), ..Default::default() };
    assert!(s.validate().unwrap_err().contains("same point"));
    let s = RenderSettings { fov: Some(180.0), ..Default::default() };
    assert!(s.validate().unwrap_err().contains("fov"));
}

#[test]
fn validation_names_the_field() {
    let s = RenderSettings { spp: Some(0), ..Default::default() };
    assert!(s.validate().unwrap_err().contains("spp"));
    let s = RenderSettings { cells_z: 31, ..Default::default() };
    assert!(s.validate().unwrap_err().contains("supercell"));
    let s = RenderSettings { width: Some(100_000), ..Default::default() };
    assert!(s.validate().unwrap_err().contains("width"));
    let s = RenderSettings { fps: Some(0.0), ..Default::default() };
    assert!(s.validate().unwrap_err().contains("fps 0"));
    let s = RenderSettings { frame: Some(5_000_000), ..Default::default() };
    assert!(s.validate().unwrap_err().contains("frame 5000000"));
    assert!(RenderSettings::default().validate().is_ok());
}
